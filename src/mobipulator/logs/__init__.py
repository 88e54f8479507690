"""Run logs as MCAP (Foxglove, Rerun and any MCAP tool open them) and their conversion.

- :mod:`~mobipulator.logs.messages`: Foxglove's well-known protobuf schemas for poses,
  estimates, wheel speeds, events, images and the scene; four schemas of our own.
- :mod:`~mobipulator.logs.recorder`: :class:`RunRecorder` writes a run as it happens.
- :mod:`~mobipulator.logs.reader`: read a log back (also one still being written or torn).
- :mod:`~mobipulator.logs.convert`: today's JSON-lines run logs to MCAP.
- :mod:`~mobipulator.logs.live`: the same messages streamed to the Foxglove app.
- :mod:`~mobipulator.logs.plan_run`: the log of ``robot run PLAN`` (link frames, commands).

Everything here needs the ``logs`` extra (``pip install 'mobipulator[logs]'``); importing this
package does not.
"""

from mobipulator.logs.messages import INSTALL_HINT, require_logs

__all__ = ["INSTALL_HINT", "require_logs"]
