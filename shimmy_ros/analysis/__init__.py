"""Offline analysis (ROS-free: numpy, scipy, matplotlib Agg, stdlib).

* :mod:`.bifurcation` — bifurcation diagrams of the single wheel (Fig. 4, 7a) and the full vehicle
  (Fig. 14a-c) by direct simulation, continuation sweeps, ε (Eq. 23); built on
  :mod:`.steady_state` (transient rule, run classification, batched runs) and :mod:`.branches`
  (clusters, branches, hysteresis).
* :mod:`.nes_study` — ε over the NES parameters (Sect. 3.2.1, 3.3) and its robustness (Eq. 25,
  Sect. 3.4, Fig. 12).
* :mod:`.timeseries` — time histories, phase planes, spectra, Poincaré points, energy (Fig. 7b, 8,
  14d-e, 15).
* :mod:`.plots` — PNG figures of all of the above; :mod:`.model_plots` — the figures of
  ``shimmy stability`` and ``shimmy simulate``; :mod:`.progress` — the one progress bar.
* :mod:`.recording` — steady-state amplitudes, frequencies and ε from recordings (bags).
* :mod:`.experiment`, :mod:`.pipeline` — scripted experiments on the ROS nodes, end to end.
* :mod:`.report` — Markdown report placing the project's numbers next to the paper's.
"""
