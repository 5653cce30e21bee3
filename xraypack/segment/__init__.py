"""The scan pipeline: volume -> rod table, one module per stage.

- :mod:`.options` - the volume, its voxel size and the options, validated;
- :mod:`.survey` - global measurements, once: container, thresholds, rod size;
- :mod:`.container` - container axis, inner radius and floor from the scan;
- :mod:`.binarise` - noise measurement, optional denoising, thresholds;
- :mod:`.distance` - exact Euclidean distance transform (``edt``);
- :mod:`.markers` - rod cores as markers; rod radius and length estimates;
- :mod:`.repair` - markers made to follow the rod model (split, merge, debris);
- :mod:`.flood` - marker-controlled watershed of the distance map;
- :mod:`.geometry` - per-label moments, rod centre, axis, length, diameter;
- :mod:`.slabs` - the per-slab chain of the stages above, and rod ownership;
- :mod:`.source` - reading a volume slab by slab (memory maps, Dask arrays);
- :mod:`.table` - rod geometry -> rod table, quality flags, summary;
- :mod:`.topcut` - the paper's artificial top cut;
- :mod:`.labelfile` - the label volume on disk;
- :mod:`.pipeline` - :func:`segment_volume`, the one driver, in memory or by z-slabs.
"""

from .pipeline import QUALITY_FLAGS, SegmentResult, segment_volume
from .topcut import apply_top_cut, rod_tops

__all__ = ["segment_volume", "SegmentResult", "QUALITY_FLAGS", "apply_top_cut", "rod_tops"]
