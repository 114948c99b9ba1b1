# The paper's Fig. 9 experiment: one flaw per trial, faces alternating A, B, each trial with and
# without the 3D relocalization on the same seed, nominal line (billetmark fig9).
base: nominal.yaml
name: fig9
flaws:
  per_billet: 1
