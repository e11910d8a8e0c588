# The bifurcation as a surface mesh (docs/method.md §2, mesh vessels): data/bifurcation.stl,
# made by scripts/make_bifurcation_mesh.py — a trunk of radius 12 along +z (0..100), a rounded
# junction, branches of radius 9 to (±35, 0, 190), three open cut ends (capped on import).
# Start and target default to 1.25 a inside the trunk's end and the -x branch's end.
vessel: {kind: mesh, file: bifurcation.stl, scale: 1.0}
rbc: {volume_fraction: 0.10, seed: 3}
