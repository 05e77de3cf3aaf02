"""VPFM's fusion step (17) as a QP."""
