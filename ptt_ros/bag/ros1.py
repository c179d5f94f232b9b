"""ROS 1 messages (as rosbags deserializes them) -> ROS 2 messages of a typestore, for replay over DDS.

Fields are matched by name against the ROS 2 definition, so fields ROS 2 dropped (std_msgs/Header's `seq`) fall
away; a field ROS 2 has and the ROS 1 message lacks is an error.
"""
from rosbags.typesys.store import Nodetype

from ptt_ros.errors import UserError


def to_ros2(msg, msgtype, typestore):
    """A deserialized message of type `msgtype` -> an instance of typestore.types[msgtype]."""
    if msgtype not in typestore.fielddefs:
        raise UserError(f'message type {msgtype} is not known to ROS 2 Jazzy; cannot replay it')
    kwargs = {}
    for name, (nodetype, desc) in typestore.fielddefs[msgtype][1]:
        if not hasattr(msg, name):
            raise UserError(f'{msgtype}: the recorded message has no field {name!r} that ROS 2 needs')
        kwargs[name] = _convert(getattr(msg, name), nodetype, desc, typestore)
    return typestore.types[msgtype](**kwargs)


def _convert(value, nodetype, desc, typestore):
    if nodetype == Nodetype.NAME:
        return to_ros2(value, desc, typestore)
    if nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        (sub_type, sub_desc), _ = desc
        if sub_type == Nodetype.NAME:
            return [to_ros2(v, sub_desc, typestore) for v in value]
    return value  # base types and numpy arrays of them carry over unchanged
