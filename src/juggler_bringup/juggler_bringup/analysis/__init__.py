"""The analyses behind ``juggler basin``, ``bifurcation``, ``stability`` and ``experiment``.

- :mod:`.basin`: basins of attraction (planar and spatial), coloured by the impacts needed to
  settle, losses by reason, a box that grows until its boundary shows;
- :mod:`.bifurcation`: the spatial juggler's bifurcation diagrams (all values at once);
- :mod:`.stability`: fixed points, Jacobians and stable regions (planar and spatial);
- :mod:`.experiment`: the paper's section 4.3, one seed or a Monte-Carlo run over seeds;
- :mod:`.sweeps`: the same list of tasks run serially, on local worker processes, or on a
  Dask distributed cluster, with identical results;
- :mod:`.progress`: the one rule for progress bars (tqdm on a terminal's stderr, never with
  ``--json``);
- :mod:`.params`: the parameters the analyses add to the systems' tables.

The analyses import the systems (:mod:`juggler_bringup.systems`); the systems import only
:mod:`.params` from here, so there is no import cycle.
"""
