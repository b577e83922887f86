"""Writing results: every file is written to a temporary name and renamed into place, so an
interrupted or failed run never leaves a half-written file nor clobbers an earlier good one."""
import json
import os
import tempfile
from pathlib import Path

import numpy as np


class OutputError(RuntimeError):
    pass


def prepare_dir(path) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"output path exists and is not a directory: {p}")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output directory {p}: {exc.strerror}") from None
    if not os.access(p, os.W_OK):
        raise OutputError(f"output directory is not writable: {p}")
    return p


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would hide results from other users
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path, data) -> Path:
    text = json.dumps(_jsonable(data), indent=2, allow_nan=False).encode()
    return _atomic(Path(path), lambda f: f.write(text))


def write_png(path, rgb_or_rgba: np.ndarray) -> Path:
    import cv2
    img = np.asarray(rgb_or_rgba)
    bgr = cv2.cvtColor(img[:, :, :3].astype(np.uint8), cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise OutputError(f"cannot encode PNG for {path}")
    return _atomic(Path(path), lambda f: f.write(buf.tobytes()))


def write_npz(path, **arrays) -> Path:
    return _atomic(Path(path), lambda f: np.savez_compressed(f, **arrays))


def write_bytes(path, data: bytes) -> Path:
    return _atomic(Path(path), lambda f: f.write(data))


def save_figure(path, fig) -> Path:
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return write_bytes(path, buf.getvalue())
