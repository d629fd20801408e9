essbench-tf 1
# magnetic_reconnection_512x512x512_float32 (one time step of a magnetic
# reconnection simulation). The interesting structures are the flux ropes and
# current sheets at the high end of the value range; the bulk of the domain
# sits at low values and is made fully transparent, leaving tube-like
# structures spread through the whole volume (paper: the most LBVH nodes of
# the 512^3 sets). Values assume a range of roughly 0.1 .. 3.5 (as in other
# tools' presets for this data set); check with `essbench info` and shift
# the 1.2 threshold if the volume looks empty or full.
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
1.2      0.0   0.0   0.0   0.0
1.6      0.10  0.30  0.90  0.02
2.2      0.30  0.80  0.90  0.08
3.0      0.95  0.85  0.30  0.20
3.5      1.0   0.95  0.80  0.30
