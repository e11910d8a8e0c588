# SI training vessel: cylinder R 50, L 100, no cells.
vessel: {kind: straight, radius: 50, length: 100}
