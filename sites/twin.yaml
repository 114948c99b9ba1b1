# The embedded simulation: every device of the line is the digital twin's (the default when no
# --site is given). A plant's site file names a backend per device, e.g.
#   camera3d: {backend: aravis, id: 192.168.10.20, depth_format: Coord3D_C16, intensity: multipart}
# (backends of a site file: sim, aravis and modbus; every setting of each: hal/include/hal/plant_backends.hpp;
# a whole plant: sites/plant_example.yaml).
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
