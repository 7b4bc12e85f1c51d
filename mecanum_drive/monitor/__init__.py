"""The bus monitor, ``mecanum-drive monitor``: the CAN bus decoded live with the DBC.

:mod:`~mecanum_drive.monitor.table` (pure: frames to per-message rows),
:mod:`~mecanum_drive.monitor.render` (pure: rows to text) and
:mod:`~mecanum_drive.monitor.listener` (the shell: a bus, a clock, a terminal).
"""
