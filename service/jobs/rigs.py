"""A model version's rig as ``diagnose_record`` takes it, and the check of an uploaded rig TOML.

A shipped rig goes by name. An uploaded TOML is written once to ``<cache>/rig-<sha256>.toml`` and
passed by path, exactly as ``polewatch diagnose --rig FILE`` does (the nominal model is cached per
path, so one text is turned into a model once per process).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import tomllib
from pathlib import Path

CACHE = Path(os.environ.get("POLEWATCH_RIG_CACHE", Path(tempfile.gettempdir()) / "polewatch-rigs"))


def check_rig_toml(text: str, *, build: bool = True):
    """The :class:`service.physics.rig.Rig` of a rig TOML text; ValueError naming the problem
    (TOML syntax, a missing or wrong field, or, with ``build``, a rig whose model cannot be built)."""
    from service.physics.rig import rig_from_dict

    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"rig TOML: {e}") from None
    try:
        rig = rig_from_dict(d, source="uploaded")
    except ValueError as e:  # the loader's own messages start with "rig"; float("a") does not
        msg = str(e)
        raise ValueError(msg if msg.startswith("rig") else f"rig TOML: a value is wrong ({msg})") from None
    except (TypeError, KeyError, IndexError, AttributeError) as e:  # a field of the wrong shape
        raise ValueError(f"rig TOML: a field has the wrong type or shape ({type(e).__name__}: {e})") from None
    if build:
        import numpy as np

        from service.physics.modal import campbell

        try:
            c = campbell(rig, [0.0], n_modes=2)
        except Exception as e:  # noqa: BLE001 (any failure of the FE model is the file's problem here)
            raise ValueError(f"rig TOML: the rotor model cannot be built from it ({type(e).__name__}: {e})") from None
        f = np.asarray(c.freq_hz, float)
        if not np.isfinite(f).all() or not (f > 0).all():
            raise ValueError("rig TOML: the rotor model has no finite first mode (check supports and stiffnesses)")
    return rig


def rig_argument(rig: str, rig_toml: str | None, cache: Path = CACHE) -> str:
    """What to pass as ``rig`` to ``diagnose_record``: the name, or the path of the cached TOML."""
    if rig_toml is None:
        return rig
    digest = hashlib.sha256(rig_toml.encode()).hexdigest()[:24]
    path = cache / f"rig-{digest}.toml"
    if not path.is_file():
        cache.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(rig_toml)
        tmp.replace(path)  # atomic: a concurrent diagnoser never reads half a file
    return str(path)
