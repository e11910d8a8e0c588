# Fig. 4H of the paper: the curved vessel with the gentler bend r1 = 5, 10 % cells.
vessel: {kind: curved, length: 500, k1: 0.05, k2: 0.02, r0: 10, r1: 5, r_avg: 25}
rbc: {volume_fraction: 0.10, scale: [1.5, 2.0], seed: 8}
