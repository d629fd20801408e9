essbench-tf 1
# christmas_tree_512x499x512_uint16 (12-bit CT of a real Christmas tree with
# ornaments). Air and the thin stand-in background are low values and fully
# transparent; the needles and branches are a mid band shown faint green, the
# trunk and the denser ornaments brighter. The thresholds are for a 12-bit
# CT range (0..4095); check the actual range with `essbench info --volume ...`
# and move the first non-zero point if the tree does not appear. The tree fills
# a cone inside its box, with air between the branches: sparse in a spatially
# intricate way (paper: 85k LBVH nodes).
# value  r     g     b     a
0        0.0   0.0   0.0   0.0
700      0.0   0.0   0.0   0.0
1000     0.10  0.45  0.10  0.02
1600     0.30  0.65  0.20  0.08
2500     0.85  0.70  0.30  0.20
4095     1.0   0.95  0.80  0.30
