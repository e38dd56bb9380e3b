"""A user ODE for tests/test_nonlinear.py: the EMPS axis written by hand as ``ode = "tests.ode_example:axis"``."""

import casadi as ca


def axis(x, u, p, d):
    """M q'' = g (u + d) - F_v q' - F_c sign(q') - offset, on CasADi symbols."""
    v = x[1]
    force = p["gain"] * (u + d) - p["viscous"] * v - p["coulomb"] * ca.sign(v) - p["offset"]
    return [v, force / p["mass"]]


def position(x):
    return x[0]
