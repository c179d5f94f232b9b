"""ptt_ros: LiDAR registration with the Point Tree Transformer.

`from ptt_ros import Registrar` is the one entry point every tool uses; it is imported lazily so that
`import ptt_ros.model` stays light (no rclpy, no Open3D).
"""

__all__ = ['Registrar', 'RegistrationResult']


def __getattr__(name):
    if name in __all__:
        from ptt_ros import registration
        return getattr(registration, name)
    raise AttributeError(name)
