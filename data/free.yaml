# Free space: no wall, no cells. The default target is one of the eight (±30, ±30, ±30).
vessel: {kind: free}
start: [0, 0, 0]
target: [30, 30, 30]
