"""Decision maker (Sec. 3.2): Mode 1 while f_hat <= f_th, Mode 2 from the first f_hat > f_th, latched."""
import numpy as np

from cosim.control import DecisionMaker, MODE_CHARGE, MODE_FAULT


def test_switches_exactly_once_at_first_exceedance():
    rng = np.random.default_rng(7)
    f = np.concatenate([rng.uniform(-0.5, 2.0, 300), [2.0], rng.uniform(0.0, 1.9, 20),
                        [2.0001], rng.uniform(-1.0, 5.0, 400)])  # falls below f_th again
    first = int(np.nonzero(f > 2.0)[0][0])
    dm = DecisionMaker(f_th=2.0)
    dm.start(0.0, (0.0,))
    modes = np.array([dm.step(float(k), 1.0, (x,))[0] for k, x in enumerate(f)])
    assert np.all(modes[:first] == MODE_CHARGE)
    assert np.all(modes[first:] == MODE_FAULT)  # latched, although f_hat drops below f_th
    assert dm.n_switches == 1 and dm.t_switch == float(first)
    assert np.count_nonzero(np.diff(modes)) == 1


def test_threshold_is_strict():
    dm = DecisionMaker(f_th=2.0)
    dm.start(0.0, (0.0,))
    assert dm.step(0.0, 1.0, (2.0,))[0] == MODE_CHARGE  # f_hat <= f_th: Mode 1
    assert dm.step(1.0, 1.0, (2.0 + 1e-12,))[0] == MODE_FAULT
