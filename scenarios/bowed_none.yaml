# The bowed billet of bowed.yaml marked by the paper's initial method (no 3D camera): as the
# paper saw on its line, most flaws are not fully covered (docs/figures.md, "Bowed billets").
base: bowed.yaml
name: bowed_none
mode: none
# expect: the paper's contrast, most flaws not fully covered. This file's 4 flaws gave none
# covered, mean 4.67 mm and p95 6.46 mm; 48 flaws on 3 billets, 13 covered, 4.40 / 7.08 mm.
expect:
  mean_dev_mm_max: 6.0
  p95_dev_mm_max: 9.0
  fully_covered_min: 0.0
  fully_covered_max: 0.5
  # Mode none: no flaw reaches Eq. 6.
  descriptor_matched_min: 0
