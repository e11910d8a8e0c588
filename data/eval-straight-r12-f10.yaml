# Evaluation vessel (docs/method.md §8): straight, R 12, L 500, cell fraction 0.10; (0,0,1) -> (0,0,499).
vessel: {kind: straight, radius: 12, length: 500}
rbc: {volume_fraction: 0.10, seed: 1}
start: [0, 0, 1]
target: [0, 0, 499]
