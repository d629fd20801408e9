essbench-tf 1
# richtmyer_meshkov_2048x2048x1920_uint8 (entropy of a Richtmyer-Meshkov
# instability, one late time step). The paper picks this set because it has
# "two prominent large regions that are either empty, or not empty but
# totally homogeneous": the low-value fluid is made fully transparent, the
# mixing layer and the other fluid are visible. The visible homogeneous
# region is thick, so its alpha is kept very low (it is there to be skipped
# badly by forced middle splits, not to be looked at).
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
30       0.0   0.0   0.0   0.0
60       0.20  0.30  0.80  0.005
128      0.40  0.70  0.60  0.02
200      0.90  0.70  0.30  0.05
255      1.0   0.90  0.70  0.08
