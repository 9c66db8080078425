"""The thesis' experiments, one module per chapter, behind one registry.

- :mod:`~swarmdrl.thesis.base`: the request a chapter runs under, its outcome, and the
  rows that set a thesis number beside ours with a verdict;
- :mod:`~swarmdrl.thesis.chapter3` (STACL, wall jumping), :mod:`~swarmdrl.thesis.chapter4`
  (TTC and the Safety Check, highway merge), :mod:`~swarmdrl.thesis.chapter5`
  (explainable DQN, round trip);
- :mod:`~swarmdrl.thesis.registry`: the chapters, ``swarmdrl reproduce``, and the
  whole-thesis report.

Everything here is built from :mod:`swarmdrl.experiments`, which knows no thesis.
"""
