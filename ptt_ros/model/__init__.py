"""The Point Tree Transformer in pure PyTorch (no ROS, no file I/O)."""
from ptt_ros.model.config import BackboneConfig, PROFILES, PTTConfig
from ptt_ros.model.network import (FirstStage, PointTreeTransformer, ScanInput, first_stage_on, prepare_first_stage,
                                  prepare_scan)

__all__ = ["BackboneConfig", "FirstStage", "PROFILES", "PTTConfig", "PointTreeTransformer", "ScanInput",
           "first_stage_on", "prepare_first_stage", "prepare_scan"]
