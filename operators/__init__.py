# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender operators over nit_addon. The transfer, retarget and morph operators arrive with the
network (see the README's status); until then there is nothing to register."""

CLASSES: tuple = ()
