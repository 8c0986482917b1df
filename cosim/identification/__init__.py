"""Identifying the controller's cell model from a plant (``cosim identify``).

* :mod:`cosim.identification.experiments` - the cell-lab experiments, each one master
  :class:`~cosim.master.System` with the project's cycler;
* :mod:`cosim.identification.fits` - the fits of their records (capacity, OCV,
  hysteresis, R0 and RC pairs, thermal);
* :mod:`cosim.identification.cell` - :func:`~cosim.identification.cell.identify`: the
  experiments, the fits and the checks, into a cell file;
* :mod:`cosim.identification.writer` - the cell file and the report.

The aging coefficients of Eqs. (5)-(6) are fitted in :mod:`cosim.aging.identify`.
"""
