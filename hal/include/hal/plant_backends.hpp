#pragma once
// The plant's device backends, chosen per device in the site file (hal/registry.hpp):
//
//   clock: steady
//   devices:
//     camera_a: {backend: aravis, id: "Basler-a2A1920-40gmBAS-40012345", trigger_source: Line1}
//     e1: {backend: modbus, address: 192.168.10.30, register: 0, counts_per_mm: 4.0}
//     io: {backend: modbus, address: 192.168.10.31, eye_detection: 0, eye_camera3d: 1, eye_chalk: 2}
//
// `modbus` (libmodbus, Modbus TCP), for e1, e2, io and the manipulator. Settings:
//   address        host name or IPv4 address of the device (required)
//   port           TCP port (502)
//   unit           Modbus unit (slave) id, 0-247 (1)
//   timeout_ms     response timeout of one request, ms (100)
//   encoders (e1, e2):
//   register       first of the two registers holding the 32-bit count (required)
//   register_type  input or holding (input)
//   word_order     high_first or low_first: which register holds the count's upper 16 bits
//                  (high_first)
//   counts_per_mm  counts per millimetre of billet travel (required, > 0)
//   latch_register first of 3 registers (of register_type) where the device latches the count
//                  at an edge of its station's photo-eye (e1: the detection eye, e2: the 3D
//                  camera's), wired to its latch input: the count (two registers, word_order),
//                  then the edge word: bits 0-14 its edge number (1-32767 and round again; 0
//                  until the first edge, or after the module starts again), bit 15 set for a
//                  rising edge (a billet came); it may not overlap `register`'s two. Unset:
//                  the device latches nothing, and an edge is placed at the count read when the
//                  controller sees the eye change, up to a tick of travel after it
//   io:
//   eye_<station>  discrete input of the photo-eye at a station (detection, camera3d, chalk)
//   alarm_<code>   coil that shows alarm <code> (a code without one is refused)
//   manipulator (the robot cell's controller, through this register map):
//   command_register  first of 10 holding registers written by Billetmark (0): target x, y, z
//                     in the manipulator's frame M (mm) and speed (mm/s), each a float32 in two
//                     registers; then the command (1 move, 2 pen down, 3 pen up, 4 stop) and its
//                     sequence number (1-65535, then 1 again; one more with every command). A
//                     move writes all 10 in one request, the others their last two.
//   status_register   first of 3 input registers read back (0): state (0 idle, 1 moving,
//                     2 fault), the sequence number of the last command taken, fault code
//   chalk_register    first of 2 input registers of the chalk holder's travel sensor (unset:
//                     the cell has none, and the controller cannot tell whether a stroke drew):
//                     the holder's compression in 0.01 mm (0: touching nothing), and 1 while
//                     it is bottomed out (else 0)
//   word_order        of the float32s, as for the encoders (high_first)
//   A command is refused as busy until the controller has taken the one before (a stop always
//   goes); until then the state reads moving.
//
// `aravis` (Aravis, GigE Vision and USB3 Vision), for camera_a, camera_b and camera3d. Settings:
//   id               the camera as Aravis names it (vendor-model-serial, or its IP address)
//                    (required)
//   pixel_format     Mono8, Mono12 or Mono16 (Mono8)
//   trigger_source   the input that the encoder's pulse divider drives, for triggering every N
//                    mm (Line1); software triggering uses the camera's Software source
//   every_mm         the travel between pulses that the divider is wired for; a request for
//                    another pitch is refused (unset: any request is taken as wired)
//   exposure_us      exposure time, us (unset: as the camera is)
//   gain             the camera's gain, in its own units (unset: as the camera is)
//   buffers          stream buffers (8)
//   encoder_chunk    chunk feature that carries the encoder count latched at exposure (e.g.
//                    EncoderValue for ChunkEncoderValue); unset: frames carry no count
//   for camera3d (a structured-light camera that speaks GenICam, triggered by software):
//   id               as above (required)
//   depth_format     Coord3D_C16 or Mono16: the pixel format of its range (Coord3D_C16)
//   depth_scale_mm   millimetres per depth unit (unset: the camera's Scan3dCoordinateScale)
//   fx_px, fy_px     focal lengths in pixels (unset: the camera's Scan3dFocalLength; fy_px
//                    defaults to fx_px)
//   cx_px, cy_px     principal point in pixels (unset: Scan3dPrincipalPointU and V)
//   invalid_value    the depth value the camera gives a pixel without a return (0)
//   intensity        none or multipart: the camera sends multipart frames and a Mono8 part of
//                    the range's size is the aligned intensity (none: frames have no
//                    intensity, and the descriptor finds no match: Eq. 6 takes the projection)
//   exposure_us      as above
//   buffers          stream buffers (4)
//   exposure_delay_ms  the camera's latency from the software trigger to the instant its
//                    frame shows the line, ms (0): the maker's figure, checked on commissioning
//                    by what `billetmark line` prints at its end (README, `line`)
//   A frame's timestamp is the line clock's time at its trigger plus exposure_delay_ms: the
//   controller places the flaw's start by the billet's travel to then.
//
// Timestamps are the line clock's time when a frame or reply reaches the host.

#include "hal/registry.hpp"

namespace billetmark::hal {

/// Makes Aravis' fake camera (id Fake_1, 512 x 512) findable: tests and demonstrations without
/// a camera on the network.
void enableAravisFakeCamera();

}  // namespace billetmark::hal
