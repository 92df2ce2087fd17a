# SPDX-License-Identifier: GPL-3.0-or-later
"""The bpy side that the operators and the panel share, one job a module: ``dependencies``
(torch and friends, and the network), ``inputs`` (which objects, and their evaluated meshes),
``outputs`` (result objects, shape keys, keyframes, mesh caches), ``progress``, ``site`` (the
dependency folder on sys.path) and ``scene`` (bodies and animations built from arrays, for the demo,
the benchmarks and the tests). They reach the core only through ``nit_addon``'s front door."""


class NitError(Exception):
    """A problem the user can fix; its message is reported as it is, with no traceback. ``short``
    is the few words the panel shows beside a greyed-out button."""

    def __init__(self, message: str, short: str | None = None):
        super().__init__(message)
        self.short = short or message
