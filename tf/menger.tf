essbench-tf 1
# Menger sponge from `essbench gen menger` (uint8: solid 255, empty 0). The
# solid is visible, the removed cross-shaped tunnels are empty. Interpolation
# between 0 and 255 makes a ramp at every face; alpha starts at 100 so the
# surface sits near the middle of that ramp. The empty space is enclosed by
# the solid at every scale, the paper's hard case for k-d trees. For a
# float32 sponge (values 0..1) scale the values by 1/255.
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
100      0.0   0.0   0.0   0.0
160      0.85  0.55  0.25  0.10
255      0.95  0.80  0.50  0.30
