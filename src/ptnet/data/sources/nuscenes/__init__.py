"""nuScenes as a scenario source: the prediction challenge's samples on the 2 Hz keyframe grid."""

from ptnet.data.sources.nuscenes.drivable_area import NuScenesDrivableArea
from ptnet.data.sources.nuscenes.source import NuScenesSource

__all__ = ["NuScenesDrivableArea", "NuScenesSource"]
