"""LiDAR scan simulator: procedural streets, real sensor models, KITTI-layout output."""
from ptt_ros.data.sim.sensors import SENSORS, SensorModel, get_sensor
from ptt_ros.data.sim.simulator import Simulator, simulate_sequence

__all__ = ['SENSORS', 'SensorModel', 'Simulator', 'get_sensor', 'simulate_sequence']
