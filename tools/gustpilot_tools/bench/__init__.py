"""Benchmark helpers of BENCHMARKS.md: the PyTorch mirror of the SAC update (`sac_update_torch`, needs
torch), the SAC update table (`sac_update_table`, tools/bench/sac-update.sh's last step) and the pymavlink
lockstep client (`lockstep_pymavlink`, needs pymavlink). Importing this package imports none of them."""
