# SI training vessel: cylinder R 25, L 100, 0.10 volume fraction of cells.
vessel: {kind: straight, radius: 25, length: 100}
rbc: {volume_fraction: 0.10, seed: 1}
