# The paper's initial method on the nominal line: no 3D relocalization, the static 2D-camera ->
# manipulator calibration plus the encoder (Fig. 9a). The chalk lands where the billet lay at
# calibration, so the billet's drift between the 2D cameras and the chalk is all in it: on this
# line about 1.4 mm mean |d| (203 flaws: p95 2.74 mm, max 3.47 mm), within what the 8 mm chalk
# covers over a 1-2 mm flaw, so nearly every flaw is still fully covered (202 of 203). The paper
# saw none of 10 covered: its line, or its hand-made initial calibration, was off by more.
base: nominal.yaml
name: nominal_none
mode: none
expect:
  mean_dev_mm_max: 2.5
  p95_dev_mm_max: 3.0
  fully_covered_min: 0.5
  # Mode none: no flaw reaches Eq. 6.
  descriptor_matched_min: 0
