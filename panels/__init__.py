# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender panels and preferences over nit_addon (see the README's status)."""

CLASSES: tuple = ()
