"""The keyboard jog tool, ``mecanum-drive jog`` (docs/jog.md).

Pure parts: :mod:`~mecanum_drive.jog.keymap` (bindings, speed scaling),
:mod:`~mecanum_drive.jog.deadman` (key timeout), :mod:`~mecanum_drive.jog.command` (keys to a
twist, with explicit time) and :mod:`~mecanum_drive.jog.screen` (status to lines).  The shell:
:mod:`~mecanum_drive.jog.session` (the drive, over the daemon or direct on the bus),
:mod:`~mecanum_drive.jog.sender` and :mod:`~mecanum_drive.jog.poller` (threads) and
:mod:`~mecanum_drive.jog.app` (curses).
"""
