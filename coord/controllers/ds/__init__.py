"""The dynamical-system methods (VPFM, VPF, DSM, Safe-HDSM): the paper's fields, one kernel."""
