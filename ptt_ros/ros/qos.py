"""QoS profiles of register_node: inputs follow the driver (sensor data, best effort), outputs are reliable."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

RELIABILITY = {'best_effort': ReliabilityPolicy.BEST_EFFORT, 'reliable': ReliabilityPolicy.RELIABLE}


def input_qos(reliability='best_effort', depth=5):
    """Subscription QoS for PointCloud2 inputs: keep-last `depth`, volatile, `reliability` ('best_effort'|'reliable').

    A best-effort subscription matches both best-effort and reliable publishers; a reliable one only reliable ones.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=RELIABILITY[reliability],
                      durability=DurabilityPolicy.VOLATILE)


def output_qos(depth=10):
    """Publisher QoS for results: reliable keep-last, so best-effort and reliable subscribers both match."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
