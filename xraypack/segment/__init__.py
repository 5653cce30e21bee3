"""The scan pipeline: volume -> rod table, one module per stage.

- :mod:`.container` - container axis, inner radius and floor from the scan;
- :mod:`.binarise` - noise measurement, optional denoising, Otsu/hysteresis;
- :mod:`.distance` - exact Euclidean distance transform (``edt``);
- :mod:`.markers` - rod cores as markers; rod radius and length estimates;
- :mod:`.repair` - markers made to follow the rod model (split, merge, debris);
- :mod:`.flood` - marker-controlled watershed of the distance map;
- :mod:`.geometry` - per-label moments, rod centre, axis, length, diameter, quality;
- :mod:`.topcut` - the paper's artificial top cut;
- :mod:`.pipeline` - :func:`segment_volume` chaining them;
- :mod:`.chunked` - :func:`segment_volume_chunked`, the same by z-slabs for
  stacks larger than memory (optionally as Dask tasks).
"""

from .chunked import segment_volume_chunked
from .pipeline import QUALITY_FLAGS, SegmentResult, segment_volume
from .topcut import apply_top_cut, rod_tops

__all__ = ["segment_volume", "segment_volume_chunked", "SegmentResult", "QUALITY_FLAGS", "apply_top_cut", "rod_tops"]
