"""Aging: the "true" degradation (NREL blast-lite, optional) and the linear Eqs. (5)-(6).

``cosim.aging.linear`` and ``cosim.aging.identify`` import without blast-lite;
``cosim.aging.truth`` needs it (``pip install -e '.[aging]'``).
"""
