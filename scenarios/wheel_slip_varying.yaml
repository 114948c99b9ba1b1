# wheel_slip with E1's slip varying along the travel, 0.3% +- 0.1% (over 0.5 m): E1's scale,
# measured over the billet's last 4 m, no longer holds for its first 10 m. At the 3D camera the
# descriptor finds each start where it is along the billet, and with Eq. 6 judged across the
# billet only, its P_sif brings that place to the chalk (beyond the paper, opt-in; the search
# window reaches 40 mm along, the tracking's error on a 14 m billet at this slip).
# docs/figures.md, "A measuring wheel that slips".
base: wheel_slip.yaml
name: wheel_slip_varying
sensors:
  e1_slip_sigma: 0.001
descriptor:
  search_half_along_mm: 40
fusion:
  along_from_descriptor: true
flaws:
  per_billet: 16
# expect: the nominal bounds (base) but for coverage: of these 16 flaws 15 are fully covered
# (p95 0.51 mm); the one left had no descriptor match (Eq. 3 above h1) and kept the scale's
# residual, 35 mm. Without fusion.along_from_descriptor 11 of 16 are.
expect:
  fully_covered_min: 0.9
