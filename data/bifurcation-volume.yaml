# The bundled bifurcation as a segmentation volume (docs/method.md §2, volume vessels):
# data/bifurcation.nii.gz, made by scripts/make_bifurcation_volume.py from data/bifurcation.yaml,
# holds the lumen as 1 a (0.5 µm) voxels, written in millimetres (scale 2000 a per mm). The
# image box cuts the lumen at the trunk's end (z = 0) and both branches (z = 270): three open
# ends. Start and target default to 1.25 a inside the two ends farthest apart along the lumen.
vessel: {kind: volume, file: bifurcation.nii.gz, scale: 2000}
rbc: {volume_fraction: 0.10, seed: 0}
