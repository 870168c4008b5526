"""Studies built on runs: reproduction, R13-H, campaign, sweep and benchmarks."""
