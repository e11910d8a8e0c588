# Evaluation vessel (docs/method.md §8): curved, r1 5, cell fraction 0.10; axis at z = 1 -> axis at z = 499.
vessel: {kind: curved, length: 500, k1: 0.05, k2: 0.02, r0: 10, r1: 5, r_avg: 25}
rbc: {volume_fraction: 0.10, seed: 1}
