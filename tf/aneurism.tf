essbench-tf 1
# aneurism_256x256x256_uint8 (rotational angiography of cerebral vessels).
# The contrast-filled vessels are the high values; the soft-tissue background
# is low and noisy. Everything below 60 is fully transparent so that only the
# vessel tree (a few percent of the voxels) is occupied, as in the paper's
# Figure 1: a sparse, thin, branching structure. Alpha is per one-voxel step
# and stays <= 0.3 so the vessels do not saturate to flat silhouettes.
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
60       0.0   0.0   0.0   0.0
100      0.75  0.15  0.10  0.03
160      0.95  0.45  0.30  0.15
255      1.0   0.90  0.80  0.30
