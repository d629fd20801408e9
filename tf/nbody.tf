essbench-tf 1
# N-body density from `essbench gen nbody` (uint8: 0 empty, 1..255 =
# 1 + 254 log(1+d)/log(1+dmax), d in particles per voxel; dmax is of the
# order of 100 at the default particle density). Below 28 (well under one
# particle per voxel: the sparse outskirts) is fully transparent; above it a
# faint glow of the clump halos rising to bright, hot-coloured cores. With
# this cut the 8^3-brick occupancy is close to the paper's (LBVH leaves):
# ~3.5k bricks at 256^3 (paper 4.4k) and ~27k at 512^3 (paper 21k): compact
# clumps with empty space between them and noisy fringes around them.
# For float32 output (values 0..1) scale the values by 1/255.
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
28       0.0   0.0   0.0   0.0
40       0.45  0.10  0.05  0.004
70       0.70  0.20  0.05  0.02
120      0.95  0.45  0.10  0.08
180      1.0   0.75  0.25  0.20
255      1.0   1.0   0.90  0.30
