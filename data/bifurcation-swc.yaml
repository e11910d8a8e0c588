# The bundled bifurcation read from its centreline file (docs/method.md §2, centreline files):
# data/bifurcation.swc holds the trunk (radius 20 a) and the two branches (radius 16 a) of
# data/bifurcation.yaml as SWC points, so this is the same network: the same lumen, flow and
# default endpoints (1 a inside the trunk's open end and the +x branch's).
vessel: {kind: network, file: bifurcation.swc, scale: 1.0}
rbc: {volume_fraction: 0.10, seed: 0}
