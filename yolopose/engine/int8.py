"""The int8 OpenVINO IR of a checkpoint: its files beside the checkpoint and their provenance.

``yolopose quantize`` (:mod:`yolopose.engine.quantize`) writes, for the checkpoint
``<prefix>.safetensors`` + ``<prefix>.json``, the quantised graph ``<prefix>.int8.xml`` +
``<prefix>.int8.bin`` and the provenance ``<prefix>.int8.json``: the
:func:`~yolopose.engine.openvino_runtime.model_key` of the weights it was quantised from (weights,
config, input size, OpenVINO version), the calibration split and image count, the quantisation
settings and the nncf / OpenVINO versions. The ``.json`` is written last and marks the files
complete.

:func:`find_int8_ir` is what ``precision="int8"`` of the OpenVINO runtime reads: it returns the
``.xml`` beside the checkpoint after checking that the provenance names the same weights (the key
is recomputed with the OpenVINO version recorded there, so a newer OpenVINO still reads an IR
of the same weights). The graph's input is that of the float IR: (B, 3, H, W) float32,
ImageNet-normalised; the runtime puts the uint8 preprocessing in front of it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from yolopose.checkpoint_format import resolve_checkpoint

FORMAT = "yolopose-int8-ir"
FORMAT_VERSION = 1
SUFFIX = ".int8"  # <prefix>.int8.{xml,bin,json}


@dataclass(frozen=True)
class Int8Files:
    """The three files of an int8 IR: graph (``.xml``), weights (``.bin``), provenance (``.json``)."""

    xml: Path
    bin: Path
    json: Path

    def missing(self) -> list[Path]:
        return [p for p in (self.xml, self.bin, self.json) if not p.is_file()]


def int8_files(prefix: str | os.PathLike) -> Int8Files:
    """The int8 files of ``prefix`` (a checkpoint's path without suffix): ``<prefix>.int8.{xml,bin,json}``."""
    base = f"{Path(prefix)}{SUFFIX}"
    return Int8Files(Path(f"{base}.xml"), Path(f"{base}.bin"), Path(f"{base}.json"))


def files_beside(checkpoint: str | os.PathLike) -> Int8Files:
    """The int8 files beside the checkpoint that ``checkpoint`` names (any form of
    :func:`~yolopose.checkpoint_format.resolve_checkpoint`)."""
    return int8_files(resolve_checkpoint(checkpoint).with_suffix(""))


def quantize_command(checkpoint: str | os.PathLike) -> str:
    """The command line that writes the int8 IR of ``checkpoint`` (for error messages)."""
    return f"yolopose quantize --checkpoint {checkpoint} --data DATA --split val"


def read_provenance(path: Path) -> dict:
    """The provenance dict of an int8 IR; ``ValueError`` naming the file when it is not one."""
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a readable int8 provenance file ({err}); rerun yolopose quantize") from err
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ValueError(f"{path}: not an int8 provenance file (format {FORMAT!r} expected); rerun yolopose quantize")
    if record.get("format_version") != FORMAT_VERSION or not all(
            isinstance(record.get(k), str) for k in ("model_key", "openvino")):
        raise ValueError(f"{path}: provenance format_version {record.get('format_version')!r} or its model_key / "
                         f"openvino fields are not the ones this version reads ({FORMAT_VERSION}); "
                         "rerun yolopose quantize")
    return record


def find_int8_ir(checkpoint: str | os.PathLike, key_for: Callable[[str], str], image_hw: tuple[int, int]) -> Path:
    """The ``.xml`` of the int8 IR beside ``checkpoint``, quantised from the weights whose key is ``key_for``.

    ``key_for(openvino_version)``: the :func:`~yolopose.engine.openvino_runtime.model_key` of the
    weights that must have been quantised, at input ``image_hw`` (pixels (H, W), for the message),
    computed with the OpenVINO version the provenance records.

    Raises:
        FileNotFoundError: a file of the three is missing (the message gives the quantize command).
        ValueError: the provenance names other weights, config or input size (model_key mismatch).
    """
    files = files_beside(checkpoint)
    missing = files.missing()
    if missing:
        raise FileNotFoundError(f"precision int8 needs the int8 IR beside the checkpoint, and "
                                f"{', '.join(str(p) for p in missing)} does not exist; run "
                                f"`{quantize_command(checkpoint)}` first (or use precision auto)")
    record = read_provenance(files.json)
    key = key_for(record["openvino"])
    if key != record["model_key"]:
        raise ValueError(f"{files.xml} was quantised from other weights than those of {checkpoint} (model_key "
                         f"{record['model_key'][:12]}... in {files.json.name}, these weights at input "
                         f"{list(image_hw)}: {key[:12]}...); the checkpoint changed after quantisation: rerun "
                         f"`{quantize_command(checkpoint)}`")
    return files.xml
