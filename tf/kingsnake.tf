essbench-tf 1
# kingsnake_1024x1024x795_uint8 (CT of a kingsnake egg with the embryo). The
# low values (air, egg fluid) are fully transparent; tissue in the 100..150
# band (where other tools put this set's iso-surfaces) shows faintly and the
# skeleton above it brightly, so the coiled embryo is what is occupied: a thin
# structure inside a larger empty shell (paper: the deepest CPU k-d trees
# besides Richtmyer-Meshkov and N-body 2K).
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
95       0.0   0.0   0.0   0.0
120      0.80  0.45  0.30  0.02
150      0.95  0.75  0.55  0.10
200      1.0   0.95  0.85  0.25
255      1.0   1.0   1.0   0.30
