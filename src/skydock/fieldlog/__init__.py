"""Flight-log analysis of carrier and child PX4 logs (the paper's outdoor evaluation).

The package works on field logs alone: it imports nothing from :mod:`skydock.sim` or
:mod:`skydock.mission` (``tests/fieldlog/test_imports.py``); the export of simulated missions
to ULog lives in :mod:`skydock.mission.ulog_export` and uses the writer here.

Modules (imported on demand; importing this package loads neither pyulog nor matplotlib):

* :mod:`skydock.fieldlog.config` -- ``FieldLogConfig``, every threshold with unit and range.
* :mod:`skydock.fieldlog.ulog_writer` -- a small ULog writer (``ULogWriter``), checked against pyulog.
* :mod:`skydock.fieldlog.px4_topics` -- field lists of the PX4 topics the writer and reader use.
* :mod:`skydock.fieldlog.reader` -- pyulog-based reading of GNSS, thrust, magnetometer, attitude,
  local position, range, in both PX4 GNSS formats.
* :mod:`skydock.fieldlog.sync` -- GNSS-UTC clock fit, WGS-84 -> local NED, ground-referenced AGL.
* :mod:`skydock.fieldlog.events` -- release/docking from the carrier's thrust step, with evidence.
* :mod:`skydock.fieldlog.metrics` -- independent flight, separation, altitudes, displacement.
* :mod:`skydock.fieldlog.attempts` -- terminal attempts (touchdowns, lift-offs) and their comparison with a reference.
* :mod:`skydock.fieldlog.result` -- ``Analysis``, the result the figures and the report draw from.
* :mod:`skydock.fieldlog.analysis` -- the end-to-end pipeline and its run-folder outputs.
* :mod:`skydock.fieldlog.summary` -- per-condition table over a folder of trials.
* :mod:`skydock.fieldlog.synthetic` -- synthetic carrier/child log pairs with known ground truth.
* :mod:`skydock.fieldlog.cli` -- ``skydock logs analyze`` and ``skydock logs summarize``.
"""

from __future__ import annotations

__all__: list[str] = []
