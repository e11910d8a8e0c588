# SI training vessel: cylinder R 50, L 100, 0.05 volume fraction of cells.
vessel: {kind: straight, radius: 50, length: 100}
rbc: {volume_fraction: 0.05, seed: 1}
