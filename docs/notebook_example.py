"""The notebook API on a bundled sample: read, segment, analyse, pandas, the voxel grid.

Run it as a script (``python docs/notebook_example.py``) or paste the cells
into a notebook; ``docs/api.md`` explains each call.
"""

import logging

import numpy as np

import xraypack as xp
from xraypack.samples import SAMPLE_ALPHA4, SAMPLE_ALPHA4_RODS

logging.basicConfig(level=logging.INFO, format="%(message)s")  # the stage lines; leave out for silence

# %% A scan in, rods out (a path, a Volume, or an array with voxel_size=)
volume = xp.read_volume(SAMPLE_ALPHA4)               # ImageJ TIFF, voxel size 0.4 mm from the file
result = xp.segment_volume(volume, progress=True)    # tqdm bars when tqdm is installed
rods = result.table
print(rods)                                          # one line: counts and the container

# %% The analysis (profiles, boundary layers) of the rods found
analysis = xp.analyse(rods, n_boot=0)                # n_boot=0: no bootstrap errors, faster
print(f"phi = {analysis.phi:.3f}, S = {analysis.S:.3f}, L = {analysis.L:.2f} mm")

# %% The rods as a DataFrame (needs pandas); the metadata is in df.attrs
df = rods.to_pandas()
trusted = df[df["quality"] == 0]
print(f"{len(trusted)} of {len(df)} rods whole and fitting the rod model; "
      f"median length {trusted['length'].median():.2f} mm")
back = xp.RodTable.from_pandas(trusted)             # and back to a rod table

# %% Voxel indices <-> the container frame of the table
grid = xp.voxel_grid(result)
label = rods.columns["label"][0]
kji = np.argwhere(result.labels == label).mean(axis=0)   # centroid of rod 0's voxels
print("rod 0: centre", np.round(rods.centers[0], 2), "mm; its voxels' centroid",
      np.round(grid.to_mm(kji), 2), "mm")

# %% Against the sample's true rods
truth = xp.read_rod_table(SAMPLE_ALPHA4_RODS)
print(f"{rods.n} rods found, {truth.n} true")

# %% In napari (not run here): layer-data tuples, as napari readers return
# import napari
# viewer = napari.Viewer()
# for data, kwargs, kind in xp.napari_layers(result, volume):
#     getattr(viewer, f"add_{kind}")(data, **kwargs)
