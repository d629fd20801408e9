essbench-tf 1
# stag_beetle_832x832x494_uint16 (12-bit industrial CT of a stag beetle).
# The air around and inside the beetle is low and fully transparent; the
# chitin shell and legs are shown, with the densest parts brightest. The beetle
# lies in the middle of a mostly empty box, so the occupied voxels form one
# compact, convex-ish object: easy for every tree (paper: shallow trees of
# ~20 nodes). Thresholds for a 0..4095 range; check with `essbench info`.
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
600      0.0   0.0   0.0   0.0
900      0.45  0.25  0.10  0.02
1500     0.70  0.45  0.20  0.10
2500     0.90  0.75  0.45  0.22
4095     1.0   0.95  0.85  0.30
