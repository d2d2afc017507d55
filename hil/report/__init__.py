"""Reports from recordings: the papers' tables, loop timing, cycle continuity and figures.

- :mod:`hil.report.runs`: one run's figures, computed by :func:`hil.run.record.summarise`
  and :class:`hil.loop.timing.CycleTimes` and checked against the controller's own result;
- :mod:`hil.report.tables`: plain-text tables;
- :mod:`hil.report.plots`: PNG figures;
- :mod:`hil.report.build`: the whole report of one or more files (``hil report``).
"""
