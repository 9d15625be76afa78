"""Studies built from many runs: controller comparison, the paper reproduction, parameter sweeps (see README.md)."""
