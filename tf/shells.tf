essbench-tf 1
# Nested shells from `essbench gen shells` (uint8 peaks: inner shell 255,
# middle 191, outer 128; smooth ramps to 0 around each). Each shell gets its
# own colour, the outer one faint so that the inner ones show through; the
# ramps below 40 and the empty space between and inside the shells are fully
# transparent. The empty space is enclosed by visible data on all sides:
# a tree over the occupied voxels cannot bound it without many splits.
# For float32 output (values 0..1) scale the values by 1/255.
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
40       0.0   0.0   0.0   0.0
128      0.20  0.40  1.0   0.04
191      0.20  0.90  0.40  0.12
255      1.0   0.50  0.15  0.30
