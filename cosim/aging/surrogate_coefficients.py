"""Coefficients of the charger's aging surrogate (generated file).

Written by ``cosim.aging.surrogate.write_coefficients_module`` from the default storage
and cycling tests of :mod:`cosim.aging.surrogate` (blast-lite as the cell lab);
regenerate with ``python -m cosim.aging.surrogate --write-coefficients``.
``tests/test_aging_surrogate.py`` checks that a fresh (shorter) identification agrees with them.

Fit at generation: R^2 calendar_q_log_rate 0.971, calendar_r_log_rate 1.000, cycle_q_level 0.987, cycle_r_rate 0.979; rows {'calendar': 2880, 'cycle_q': 1201, 'cycle_r': 1201}.
"""

# the fields of cosim.aging.surrogate.SurrogateCoefficients (plain data: this module
# imports nothing, so the module that loads it is not imported back)
IDENTIFIED = dict(
    b=(-23.524893597770156, -3.11078450341218, 1.6646026023566771, -7.368217377937163, 3.980295743173114, -2.061588277191707),
    m=(0.19857166688610486, 1.306088071319622, -0.7339290792240465),
    beta=(0.09519854252249035, 0.1410343979297038, -0.36702769252224293, 0.13444419690792428, -0.220600647136104),
    N_b=499.99999999999994,
    n_b=3.0,
    a=(-1.9778135340991076e-06, 2.1400763419198434e-05, -1.791214421353571e-05, 9.448748043785997e-06, 2.7011799499387603e-06),
    d=(-21.094625951341794, -8.638867506975814, -1.621599500305978, 3.417475577645876, -2.3639417722718434, -5.803627820978856e-14),
    e=(9.232048183673806e-06, 2.8131838352565072e-05, -1.727597993284996e-05, -8.195293258379923e-06, -1.386304428990898e-05),
)
