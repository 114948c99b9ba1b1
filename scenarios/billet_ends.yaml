# Flaws at a billet's very ends: three billets back to back, each with one flaw starting 5 mm
# behind its head and one ending 5 mm before its tail. The 2D frames must show each billet from
# its head to its tail (the trigger restarts at each head; E1's wheel stands at the detection
# eye), the detector must not cut a line at the tail, and the controller must end a billet's
# detection on time, so that the last billet's tail flaw is marked too. Any stretch of a billet
# in no frame is an alarm, and this scenario allows none.
# What the ends cost (this build, the EPYC VM): the tail flaws are marked_fallback, as the billet's
# tail leaves encoder E2 before their stroke ends and the chalk follows the line speed from
# there; a head flaw moves by up to about 1.1 mm between the 3D camera and the chalk, as the
# head rides onto the roller beyond the chalk (the audit's transport term), so the p95 is
# bounded at 1.5 mm (1.21 mm on its 6 flaws), not the nominal 1.0 mm. With the pose refresh
# (--set line.pose_refresh=true) the head flaws' motion is taken in: 0.74 mm p95.
base: nominal.yaml
name: billet_ends
billet:
  count: 3
  gap_m: 0.5
flaws:
  per_billet: 2
  at_ends: true
  head_margin_mm: 5
  tail_margin_mm: 5
expect:
  detected_min: 1.0
  marked_min: 1.0
  fully_covered_min: 1.0
  p95_dev_mm_max: 1.5
  false_detections_max: 0
  alarms_max: 0
