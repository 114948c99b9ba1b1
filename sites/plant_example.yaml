# The shape of a plant's site file: the 2D cameras and the 3D camera on GigE Vision (Aravis), the
# encoders and the line's I/O and the robot cell's controller on Modbus TCP (libmodbus). Check the
# devices with
#   billetmark devices --site sites/plant_example.yaml --out devs
# Every setting of each backend: hal/include/hal/plant_backends.hpp.
site: plant-line-2
clock: steady
devices:
  camera_a: {backend: aravis, id: Basler-a2A1920-40gmBAS-40012345, trigger_source: Line1, every_mm: 100, encoder_chunk: EncoderValue}
  camera_b: {backend: aravis, id: Basler-a2A1920-40gmBAS-40012346, trigger_source: Line1, every_mm: 100, encoder_chunk: EncoderValue}
  camera3d: {backend: aravis, id: 192.168.10.20, depth_format: Coord3D_C16, intensity: multipart}
  # Each encoder module latches its count at its station's photo-eye (latch_register, 3 registers).
  e1: {backend: modbus, address: 192.168.10.30, register: 0, counts_per_mm: 4.0, timeout_ms: 100, latch_register: 4}
  e2: {backend: modbus, address: 192.168.10.30, register: 2, counts_per_mm: 4.0, timeout_ms: 100, latch_register: 7}
  io: {backend: modbus, address: 192.168.10.31, eye_detection: 0, eye_camera3d: 1, eye_chalk: 2, alarm_camera3d_timeout: 16}
  manipulator: {backend: modbus, address: 192.168.10.40, command_register: 100, status_register: 100}
