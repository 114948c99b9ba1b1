# The slipping wheel of wheel_slip.yaml, tracked as the paper does: each flaw is reported short
# of its start by 0.3% of its distance from the head, the chalk comes that much early and misses
# its end. The flaws are still found and chalked on their line: none is a false detection.
base: wheel_slip.yaml
name: wheel_slip_unscaled
line:
  e1_scale_from_e2: false
# expect: most flaws not fully covered (this file's 4 gave 1; 48 on 3 billets, 9), across the
# face as accurate as the nominal line (p95 0.37 mm here). The 3D frame is taken when the
# reported start reaches the camera, up to 0.3% of its distance from the head before the true
# one, so the descriptor finds fewer starts within its window (1 of 4 here).
expect:
  fully_covered_min: 0.0
  fully_covered_max: 0.5
  descriptor_matched_min: 0.0
