"""Coefficients of Eqs. (5)-(6) identified from blast-lite (generated file).

Written by ``cosim.aging.identify.write_coefficients_module`` from
``run_aging_fit`` with its default settings (blast-lite 1.1.0 Lfp_Gr_SonyMurata3Ah_Battery, break-in kept:
True, 20 training protocols, 365 days each);
regenerate with ``python -m cosim.aging.identify OUT_DIR --write-coefficients``.
``tests/test_aging_identify.py`` checks that a fresh identification reproduces them.

Regressors (cycle-averaged rate laws, see cosim.aging.linear): theta [1/C] or R [Ohm],
mean SOC, mean T [K], mean charging current I [A] (< 0), DOD; time in s.

Fit quality at generation: training rate R^2 0.656 (theta), 0.740 (R);
held-out rate R^2 0.689 (theta), 0.744 (R); held-out one-year
fade error <= 1.41 points (max over the year 2.67),
resistance-rise error <= 4.49 points.
"""
from ..cell import AgingCoefficients

IDENTIFIED = AgingCoefficients(
    K_theta=(
        -1.1493228388652147e-07,
        6.518379010462179e-13,
        1.0536942944506086e-13,
        -3.6554652262025323e-13,
        2.9824209306835926e-12,
    ),
    K_R=(
        -7.214967839223032e-09,
        -5.99728181854849e-10,
        2.6269067045011286e-12,
        2.4752354802450472e-11,
        -2.8059409049865046e-10,
    ),
)
