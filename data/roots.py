"""Data roots, recognised by their content: the ESE650 layout (imu/, vicon/, cam/), a folder of BROAD trials, a
folder of a user's SI recordings with their truth files."""
from __future__ import annotations

import json
import re
from pathlib import Path

from .mat import BROAD_TRIAL
from .model import InputError


class DataRoot:
    """A folder laid out as imu/imuRawN.mat, vicon/viconRotN.mat, cam/camN.mat."""

    kind = "ese650"

    def __init__(self, root, cam_dir=None):
        self.root = Path(root)
        if not (self.root / "imu").is_dir():
            raise InputError(f"{self.root}: not a data root (expected a folder 'imu/' with imuRawN.mat files, BROAD "
                             f"trials NN_name.mat or SI recordings NN_name.csv)")
        self.cam_dir = Path(cam_dir) if cam_dir else self.root / "cam"

    def datasets(self) -> list[int]:
        out = []
        for p in (self.root / "imu").glob("imuRaw*.mat"):
            m = re.fullmatch(r"imuRaw(\d+)\.mat", p.name)
            if m:
                out.append(int(m.group(1)))
        if not out:
            raise InputError(f"{self.root / 'imu'}: no imuRawN.mat files")
        return sorted(out)

    def imu_path(self, n: int) -> Path:
        return self.root / "imu" / f"imuRaw{n}.mat"

    def vicon_path(self, n: int) -> Path:
        return self.root / "vicon" / f"viconRot{n}.mat"

    def cam_path(self, n: int) -> Path:
        return self.cam_dir / f"cam{n}.mat"

    def has_vicon(self, n: int) -> bool:
        return self.vicon_path(n).is_file()


class _NumberedFolder:
    """A folder of numbered recordings (``NN_name`` + the kind's suffix), with an optional ``trials.json`` that
    lists each recording's groups (by its stem)."""

    kind = ""
    PATTERN: re.Pattern
    WHAT = ""

    def __init__(self, root):
        self.root = Path(root)
        self.cam_dir = self.root / "cam"
        self._trials = {}
        for p in sorted(self.root.iterdir()):
            m = self.PATTERN.fullmatch(p.name)
            if m and p.is_file():
                n = int(m.group(1))
                if n in self._trials:
                    raise InputError(f"{self.root}: two recordings numbered {n} ({self._trials[n].name}, {p.name})")
                self._trials[n] = p
        if not self._trials:
            raise InputError(f"{self.root}: no {self.WHAT}")
        self.meta = {}
        meta = self.root / "trials.json"
        if meta.is_file():
            try:
                self.meta = json.loads(meta.read_text()).get("trials", {})
            except (json.JSONDecodeError, UnicodeDecodeError, AttributeError) as e:
                raise InputError(f"{meta}: not a readable trials.json ({type(e).__name__})") from None

    @classmethod
    def recognise(cls, root) -> bool:
        root = Path(root)
        return root.is_dir() and not (root / "imu").is_dir() and any(
            cls.PATTERN.fullmatch(p.name) for p in root.iterdir())

    def datasets(self) -> list[int]:
        return sorted(self._trials)

    def trial_path(self, n: int) -> Path:
        return self._trials[n]

    def imu_path(self, n: int) -> Path:
        return self._trials[n]

    def name(self, n: int) -> str:
        return self._trials[n].stem

    def groups(self, n: int) -> list[str]:
        return list(self.meta.get(self.name(n), {}).get("groups", []))

    def cam_path(self, n: int) -> Path:
        return self.cam_dir / f"cam{n}.mat"

    def has_vicon(self, n: int) -> bool:
        return False


class BroadRoot(_NumberedFolder):
    """A folder of BROAD trials (``NN_name.mat``, optional ``trials.json`` with each trial's groups)."""

    kind = "broad"
    PATTERN = BROAD_TRIAL
    WHAT = "BROAD trials (NN_name.mat files)"


SI_RECORDING = re.compile(r"(\d+)_([A-Za-z0-9_-]+)\.csv")
SI_TRUTH_SUFFIXES = (".truth.csv", ".truth.tum")


class SiRoot(_NumberedFolder):
    """A folder of a user's SI recordings: ``NN_name.csv`` (SI IMU CSV, any rate), each with its truth, if any,
    beside it as ``NN_name.truth.csv`` (``t_s,qw,qx,qy,qz``) or ``NN_name.truth.tum``, sensor to world, in the
    recording's clock; optional ``trials.json`` as for BROAD."""

    kind = "si"
    PATTERN = SI_RECORDING
    WHAT = "SI recordings (NN_name.csv files)"

    def truth_path(self, n: int) -> Path | None:
        """Recording n's truth file, or None."""
        stem = self._trials[n].with_suffix("")
        found = [p for p in (Path(f"{stem}{s}") for s in SI_TRUTH_SUFFIXES) if p.is_file()]
        if len(found) > 1:
            raise InputError(f"{self.root}: recording {n} has two truth files ({found[0].name}, {found[1].name})")
        return found[0] if found else None


SI_ROOT_KINDS = (BroadRoot.kind, SiRoot.kind)  # the roots whose recordings are SI (no calibration to SI units)


def open_root(root, cam_dir=None):
    """The data root at ``root``, recognised by its content: ESE650 layout (imu/, vicon/), BROAD trials or SI
    recordings with their truth files."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: data root not found")
    from .asl import AslRoot
    for kind in (BroadRoot, SiRoot, AslRoot):
        if kind.recognise(root):
            return kind(root)
    return DataRoot(root, cam_dir)
