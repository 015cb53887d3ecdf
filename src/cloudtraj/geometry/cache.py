"""An on-disk cache of built :class:`~cloudtraj.geometry.collision.CollisionModel`\\ s.

Building a model at a fine resolution costs seconds (the distance grids); loading it
back costs a fraction of that. :func:`cached_collision_model` takes the arguments of
``CollisionModel(...)``, hashes everything the model depends on (every cloud's name and
point bytes, the pairs, margin, resolution, max_distance and any other argument, this
cache's format version and the source of the collision module), and loads the model from
``<cache folder>/collision-<hash>.npz`` if it is there, else builds it and stores it.

* Files are written with :func:`numpy.savez` (no pickle) to a temporary file in the same
  folder and moved into place with :func:`os.replace`, so a reader never sees half a file.
* Files are read with ``allow_pickle=False`` and trusted only if the format version, the
  key and a CRC-32 of every array match; anything else (a truncated, corrupt or foreign
  file) is ignored with a :class:`CacheWarning` and the model is rebuilt and stored anew.
* The folder: ``CLOUDTRAJ_CACHE_DIR`` if set, else platformdirs' user cache folder for
  ``cloudtraj`` if platformdirs is installed, else ``$XDG_CACHE_HOME/cloudtraj`` or
  ``~/.cache/cloudtraj``.
* Disabled by ``CLOUDTRAJ_NO_CACHE=1`` (the CLI's ``--no-cache`` sets it) or
  ``cache=False``. A cache folder that cannot be written only costs the rebuild.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import warnings
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cloudtraj.geometry.collision import CollisionModel
from cloudtraj.geometry.pointcloud import PointCloud

__all__ = ["CacheWarning", "cache_dir", "cache_enabled", "cached_collision_model"]

log = logging.getLogger(__name__)

#: bump when the stored layout or the meaning of a stored array changes
FORMAT_VERSION = 1
_MAGIC = "cloudtraj-collision-model"
_ENV_DIR = "CLOUDTRAJ_CACHE_DIR"
_ENV_OFF = "CLOUDTRAJ_NO_CACHE"


class CacheWarning(UserWarning):
    """A cache file was unusable (corrupt, foreign, stale) or could not be written."""


def cache_dir() -> Path:
    """The folder of the cache files (see the module docstring); not created here."""
    env = os.environ.get(_ENV_DIR, "").strip()
    if env:
        return Path(env).expanduser()
    try:
        import platformdirs

        return Path(platformdirs.user_cache_dir("cloudtraj", appauthor=False))
    except ImportError:  # pragma: no cover - platformdirs is usually installed
        xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
        return (Path(xdg) if xdg else Path.home() / ".cache") / "cloudtraj"


def cache_enabled() -> bool:
    """False when ``CLOUDTRAJ_NO_CACHE`` is set to anything but ``""`` or ``"0"``."""
    return os.environ.get(_ENV_OFF, "").strip() in ("", "0")


def _source_digest() -> str:
    """SHA-256 of the collision module's source: any change to the build invalidates."""
    import cloudtraj.geometry.collision as mod

    try:
        return hashlib.sha256(Path(str(mod.__file__)).read_bytes()).hexdigest()
    except OSError:  # pragma: no cover - a frozen install without sources
        import cloudtraj

        return str(getattr(cloudtraj, "__version__", "unknown"))


def _feed(h: Any, value: Any) -> None:
    """Hash a canonical, typed encoding of an argument; TypeError for what it cannot."""
    if isinstance(value, PointCloud):
        value = value.points
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"nd:{a.dtype.str}:{a.shape}:".encode())
        h.update(a.tobytes())
    elif value is None or isinstance(value, bool | int | float | str | np.number | np.bool_):
        v = value.item() if isinstance(value, np.generic) else value
        h.update(f"{type(v).__name__}:{v!r};".encode())
    elif isinstance(value, dict):
        h.update(f"dict:{len(value)}:".encode())
        for k in sorted(value, key=str):
            _feed(h, str(k))
            _feed(h, value[k])
    elif isinstance(value, Sequence):
        h.update(f"seq:{len(value)}:".encode())
        for v in value:
            _feed(h, v)
    else:
        raise TypeError(f"cannot hash a {type(value).__name__} for the cache key")


def model_key(*args: Any, **kwargs: Any) -> str:
    """The cache key (hex SHA-256) of ``CollisionModel(*args, **kwargs)``."""
    h = hashlib.sha256()
    _feed(h, (_MAGIC, FORMAT_VERSION, _source_digest()))
    _feed(h, list(args))
    _feed(h, dict(kwargs))
    return h.hexdigest()


def _state(model: CollisionModel) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """The model's attributes as arrays and JSON values, or None if one is neither."""
    arrays: dict[str, np.ndarray] = {}
    plain: dict[str, Any] = {}
    for k, v in vars(model).items():
        if isinstance(v, np.ndarray):
            if v.dtype.hasobject:
                return None
            arrays[k] = v
        elif isinstance(v, tuple) and all(isinstance(x, str) for x in v):
            plain[k] = {"tuple": list(v)}
        elif v is None or isinstance(v, bool | int | float | str):
            plain[k] = {"value": v}
        else:
            return None
    return arrays, plain


def _crc(a: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(a).reshape(-1).view(np.uint8).data)


def save_model(model: CollisionModel, path: Path, key: str) -> bool:
    """Store ``model`` at ``path`` atomically; False (with a warning) if it could not."""
    st = _state(model)
    if st is None:
        log.info("collision model not cached: an attribute is neither an array nor plain")
        return False
    arrays, plain = st
    meta = {
        "magic": _MAGIC,
        "version": FORMAT_VERSION,
        "key": key,
        "plain": plain,
        "arrays": {
            k: {"dtype": a.dtype.str, "shape": list(a.shape), "crc32": _crc(a)}
            for k, a in arrays.items()
        },
    }
    payload = {f"a_{k}": np.ascontiguousarray(a) for k, a in arrays.items()}
    payload["meta"] = np.array(json.dumps(meta))
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **payload)  # type: ignore[arg-type]
        os.replace(tmp, path)
        tmp = None
        return True
    except OSError as exc:
        warnings.warn(f"could not write the collision cache {path}: {exc}", CacheWarning, 2)
        return False
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def load_model(path: Path, key: str) -> CollisionModel:
    """Load a stored model; ValueError (or OSError) if the file is not a sound one for
    ``key``. Nothing of the file is used before every check has passed."""
    with np.load(path, allow_pickle=False) as z:
        if "meta" not in z.files:
            raise ValueError("no metadata")
        meta = json.loads(str(z["meta"][()]))
        if not isinstance(meta, dict) or meta.get("magic") != _MAGIC:
            raise ValueError("not a cloudtraj collision model")
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(f"format version {meta.get('version')!r}, expected {FORMAT_VERSION}")
        if meta.get("key") != key:
            raise ValueError("stored for other inputs (key differs)")
        specs = meta["arrays"]
        want = {f"a_{k}" for k in specs} | {"meta"}
        if set(z.files) != want:
            raise ValueError("arrays missing or extra")
        arrays: dict[str, np.ndarray] = {}
        for k, spec in specs.items():
            a = z[f"a_{k}"]
            if a.dtype.str != spec["dtype"] or list(a.shape) != spec["shape"]:
                raise ValueError(f"array {k} has the wrong dtype or shape")
            if _crc(a) != spec["crc32"]:
                raise ValueError(f"array {k} fails its CRC-32")
            arrays[k] = a
    model = CollisionModel.__new__(CollisionModel)
    for k, v in meta["plain"].items():
        setattr(model, k, tuple(v["tuple"]) if "tuple" in v else v["value"])
    for k, a in arrays.items():
        setattr(model, k, a)
    if set(vars(model)) != set(specs) | set(meta["plain"]):
        raise ValueError("attributes missing")
    return model


def cached_collision_model(*args: Any, cache: bool | None = None, **kwargs: Any) -> CollisionModel:
    """``CollisionModel(*args, **kwargs)``, loaded from the cache when stored there.

    Parameters
    ----------
    *args, **kwargs
        The arguments of :class:`~cloudtraj.geometry.collision.CollisionModel`.
    cache : bool, optional
        False builds without reading or writing the cache; default :func:`cache_enabled`.

    Returns
    -------
    CollisionModel
        Built, or loaded with exactly the arrays a build gives (same results, bit for bit).
    """
    use = cache_enabled() if cache is None else bool(cache)
    if not use:
        return CollisionModel(*args, **kwargs)
    try:
        key = model_key(*args, **kwargs)
    except TypeError as exc:
        log.info("collision model not cached: %s", exc)
        return CollisionModel(*args, **kwargs)
    path = cache_dir() / f"collision-{key[:40]}.npz"
    if path.is_file():
        try:
            model = load_model(path, key)
            log.info("collision model loaded from %s", path)
            return model
        except Exception as exc:  # noqa: BLE001 - any unreadable file is rebuilt
            warnings.warn(
                f"ignored the collision cache file {path} ({type(exc).__name__}: {exc}); "
                "rebuilding it",
                CacheWarning,
                stacklevel=2,
            )
    model = CollisionModel(*args, **kwargs)
    save_model(model, path, key)
    return model
