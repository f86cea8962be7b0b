"""Many runs: Hydra sweeps, dry runs and their cost estimates, the machine's cores split between jobs,
and the validation of a composed config before anything starts. The top of the import order."""
