# SI training vessel: cylinder R 12, L 100, 0.10 volume fraction of cells.
vessel: {kind: straight, radius: 12, length: 100}
rbc: {volume_fraction: 0.10, seed: 1}
