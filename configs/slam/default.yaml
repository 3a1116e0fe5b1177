# What `make run` runs: the paper's system (A-LOAM + LCR-Net relocalization and loop closing) on the
# built-in synthetic sequence. `lcr slam aloam_sc_icp` runs the classical baseline of the comparison.
defaults:
  - aloam_lcrnet
output_dir: outputs/default
