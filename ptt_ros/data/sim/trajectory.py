"""Vehicle motion along a Route at the sensor rate: lane keeping and lane changes, speed limits, stops, body roll/pitch.

`drive(...)` -> (K, 4, 4) float64 world poses of the LiDAR (x forward, y left, z up) at t = k / rate.
"""
import numpy as np

from ptt_ros.data.sim.route import _smooth

ACCEL, DECEL, LATERAL = 1.5, 2.5, 2.0     # m/s^2


def _speed_profile(route, start_index, start_speed):
    """Speed (P,) along the route obeying limits, stops, acceleration and braking."""
    limit = route.speed_limit.copy()
    for s_stop, _ in route.stops:
        limit[int(s_stop / route.step)] = 0.0
    v = limit.copy()
    v[start_index] = min(v[start_index], start_speed)
    ds = route.step
    for i in range(start_index, len(v) - 1):
        v[i + 1] = min(v[i + 1], np.sqrt(v[i] ** 2 + 2 * ACCEL * ds))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * DECEL * ds))
    return v


def _lane_offsets(route, rng):
    """Lateral offset (P,) of the vehicle from the centreline (right-hand traffic: negative), with lane changes."""
    target = np.empty(len(route.xy))
    i = 0
    while i < len(target):
        n = int(rng.uniform(100.0, 300.0) / route.step)
        lanes = route.lanes[i]
        lane = rng.integers(0, lanes)
        target[i:i + n] = -(lane + 0.5)
        i += n
    target = target * route.lane_width
    target = np.maximum(target, -(route.lanes - 0.5) * route.lane_width)   # stay on the road where it narrows
    window = int(20.0 / route.step)
    return _smooth(_smooth(target, window), window)


def drive(route, terrain, rng, frames, mount_height, rate=10.0, start_s=60.0):
    """Poses (frames, 4, 4) of a LiDAR mounted mount_height above the road on a vehicle driving the route."""
    start_index = int(start_s / route.step)
    v_profile = _speed_profile(route, start_index, rng.choice([0.0, np.inf]))
    lateral = _lane_offsets(route, rng)
    s_grid = route.s
    substeps = 10
    dt = 1.0 / rate / substeps
    s, hold, served = start_s, 0.0, set()
    s_frames, v_frames = [], []
    for step in range(frames * substeps):
        if step % substeps == 0:
            s_frames.append(s)
            v_frames.append(0.0 if hold > 0 else np.interp(s, s_grid, v_profile))
        if hold > 0:
            hold -= dt
            continue
        v = max(np.interp(s, s_grid, v_profile), 0.4)
        s_next = min(s + v * dt, route.length)
        for k, (s_stop, dwell) in enumerate(route.stops):
            if k not in served and s < s_stop <= s_next:
                served.add(k)
                hold = dwell
        s = s_next
    s_frames, v_frames = np.asarray(s_frames), np.asarray(v_frames)
    d = np.interp(s_frames, s_grid, lateral)
    d_slope = np.interp(s_frames, s_grid, np.gradient(lateral, route.step))
    xy, heading = route.at(s_frames, d)
    kappa = np.interp(s_frames, s_grid, route.curvature)
    yaw = heading + np.arctan(d_slope)
    accel = np.gradient(v_frames, 1.0 / rate) if frames > 1 else np.zeros(frames)
    t = np.arange(frames) / rate
    wobble = [np.radians(0.15) * np.sin(2 * np.pi * rng.uniform(0.3, 1.5) * t + rng.uniform(0, 2 * np.pi))
              for _ in range(3)]
    pitch = np.radians(-0.4) * accel + wobble[0]
    roll = np.radians(0.3) * v_frames ** 2 * kappa + wobble[1]
    z = terrain.height(xy) + mount_height + 0.01 * wobble[2] / np.radians(0.15)
    grad = terrain.gradient(xy)
    return np.stack([pose_at(xy[k], z[k], yaw[k], grad[k], pitch[k], roll[k]) for k in range(frames)])


def pose_at(xy, z, yaw, grad, pitch, roll):
    """(4, 4) pose at xy (2,), height z, heading yaw, on ground of gradient grad (2,), then pitched and rolled."""
    up = np.array([-grad[0], -grad[1], 1.0])
    up /= np.linalg.norm(up)
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    fwd -= fwd @ up * up
    fwd /= np.linalg.norm(fwd)
    rot = np.stack([fwd, np.cross(up, fwd), up], axis=1)
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    r_pitch = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    r_roll = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    pose = np.eye(4)
    pose[:3, :3] = rot @ r_pitch @ r_roll
    pose[:3, 3] = [xy[0], xy[1], z]
    return pose
