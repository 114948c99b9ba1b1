# The nominal line with E1's measuring wheel slipping 0.3% of the billet's travel (a wet wheel at
# the MT station; its counts per mm stay the calibrated ones), and the billet tracked in E1's
# scale as measured against E2 while both wheels roll on it (beyond the paper, opt-in):
# docs/figures.md, "A measuring wheel that slips".
base: nominal.yaml
name: wheel_slip
sensors:
  e1_slip_fraction: 0.003
line:
  e1_scale_from_e2: true
# expect: the nominal line's bounds (base), met with the slip taken out: this file's 4 flaws
# fully covered, p95 0.39 mm; 48 on 3 billets, 48, p95 0.74 mm.
