"""Argument types shared by the ``ycb-grasp`` subcommands (cheap to import: no MuJoCo, no torch)."""

from __future__ import annotations

import argparse

import ycbv


def object_name(text: str) -> str:
    """argparse ``type`` of an object argument: a name, short name, YCB code or obj_id -> the full name
    (:func:`ycbv.obj_id_of`); an unknown or ambiguous one is refused with the reason."""
    try:
        return ycbv.name_of(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from err
