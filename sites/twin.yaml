# The embedded simulation: every device of the line is the digital twin's (the default when no
# --site is given). A plant's site file names a backend per device, e.g.
#   camera3d: {backend: aravis, address: 192.168.10.21}
# (backends of this build: sim; `billetmark run --site FILE` says which exist when one is not).
site: twin
clock: sim
devices:
  camera_a: sim
  camera_b: sim
  camera3d: sim
  e1: sim
  e2: sim
  manipulator: sim
  io: sim
