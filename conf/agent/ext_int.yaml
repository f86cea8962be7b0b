# agent=ext_int: extrinsic + intrinsic, coefficients 1 and 0.01, with dones (the paper's sparse-reward table).
name: ext_int
ext_coeff: 1.0
int_coeff: 0.01
use_dones: true
