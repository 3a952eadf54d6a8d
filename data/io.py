"""Atomic output (a temporary file in the same folder, then a rename) and the reading of text files and CSV tables
that every reader shares: a missing, unreadable or malformed file is an InputError naming the file."""
from __future__ import annotations

import contextlib
import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .model import InputError

IMU_CSV_HEADER = "t_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2"
TRACK_CSV_HEADER = "t_s,qw,qx,qy,qz"


def _claim(path: str | os.PathLike, overwrite: bool, hint: str) -> Path:
    """``path`` as a Path whose parent exists; InputError if it exists and may not be overwritten."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise InputError(f"{path}: exists already ({hint})")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, overwrite: bool = True):
    """Yield a temporary path beside ``path``; on success rename it onto ``path``, on error remove it."""
    path = _claim(path, overwrite, "pass --force to overwrite")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, overwrite: bool = False):
    """Yield a temporary folder beside ``path``; on success rename it to ``path``. Never half-written."""
    path = _claim(path, overwrite, "choose another --out or pass --force")
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_text(path, text: str, overwrite: bool = True) -> None:
    with atomic_path(path, overwrite) as tmp:
        tmp.write_text(text)


def read_text(path: Path) -> str:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        return path.read_text(encoding="utf-8-sig")  # a byte-order mark (spreadsheet exports) is not text
    except (UnicodeDecodeError, OSError) as e:
        raise InputError(f"{path}: cannot read as text ({type(e).__name__})") from None


def read_table(path, header: str, ncol: int, lines: list | None = None) -> np.ndarray:
    """The numeric rows of a CSV table at path whose first line (of ``lines``, default the file's) is ``header``."""
    path = Path(path)
    lines = read_text(path).splitlines() if lines is None else lines
    if not lines:
        raise InputError(f"{path}: file is empty")
    got = lines[0].strip().replace(" ", "")
    if got != header:
        raise InputError(f"{path}: header is '{lines[0].strip()[:80]}', expected '{header}'")
    body = [ln for ln in lines[1:] if ln.strip()]
    if not body:
        raise InputError(f"{path}: no data rows after the header")
    try:
        a = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
    except ValueError as e:
        raise InputError(f"{path}: unreadable row ({str(e).splitlines()[0][:100]})") from None
    if a.shape[1] != ncol:
        raise InputError(f"{path}: rows have {a.shape[1]} columns, expected {ncol}")
    return a
