"""The golden set (`golden.py`): public calls, one per capability, against the numbers they
returned when recorded, so that a restructuring of the library that is meant to change no
number is seen to change none. After an intended change, rerun `python tests/golden.py NAME`
and say in the commit why the numbers moved.

Tolerances. A case whose orbit is solved to 1e-11 (golden.TIGHT) is defined to rounding: a
reordering of floating-point sums moves a result by its rounding amplified by the run's stiff
solves, measured at about 1e5 eps = 2e-11 relative (the float32 probe of the roll-symmetry
test, tests/test_periodic.py), so 1e-9 of each quantity's scale (its largest entry; the mean
speed for the error bound) allows 50x that. The other cases stop where an iterative solve
stops, and a reordering may stop it one iterate earlier or later: see `RTOL`.
"""

import json

import numpy as np
import pytest
from golden import CASES, PATH, ROBOT

GOLDEN = json.loads(PATH.read_text())
RTOL = {
    # The default orbit tolerance, 1e-8 on the residual: the recorded run stopped at a
    # residual of 7.6e-11, 1.8e-10 from the converged speed (measured against tol 1e-11); a
    # stop anywhere under 1e-8 is then, linearly, within 2.4e-8.
    "default_controlled": 3e-8,
    # The implicit gradient's adjoint solve (GMRES) stops at a relative residual of 1e-8
    # (`PeriodicOrbit.gmres_tol`): 1e-7 allows that residual's amplification up to 10. A
    # calibration or design step is one such gradient (or Jacobian) applied.
    "gradient": 1e-7, "calibration_step": 1e-7, "design_step": 1e-7,
}


def _numeric(value):
    return not isinstance(value, str | int) and not (
        isinstance(value, list) and value and isinstance(value[0], str))


@pytest.mark.parametrize("name", sorted(CASES))
def test_public_calls_return_the_recorded_numbers(name):
    got, want = CASES[name](), GOLDEN[name]
    assert sorted(got) == sorted(want), name
    rtol = RTOL.get(name, 1e-9)
    for key, value in want.items():
        if not _numeric(value):  # a status, a list of them, a resolution: equal
            assert got[key] == value, (name, key)
            continue
        # The error bound is a difference of the run and its coarser companions: it is known
        # to the speed's rounding, not to its own. The torque on a held robot's pin is zero to
        # rounding (it turns freely; measured 1e-25 N m): its scale is thrust x tail length.
        ref = {"speed_error": want.get("mean_speed"),
               "mean_torque": want.get("mean_thrust", 0.0) * float(ROBOT.tail_length),
               "max_torque": want.get("mean_thrust", 0.0) * float(ROBOT.tail_length),
               }.get(key, value)
        np.testing.assert_allclose(np.asarray(got[key], float), np.asarray(value, float), rtol=0,
                                   atol=rtol * float(np.max(np.abs(ref))),
                                   err_msg=f"{name}.{key}")
