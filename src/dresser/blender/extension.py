"""``dresser blender-addon -o dresser.zip``: an installable Blender extension (Blender 4.2+ format).

The zip holds ``blender_manifest.toml``, an ``__init__.py`` whose ``register()`` / ``unregister()`` are
:mod:`dresser.blender`'s, and under ``wheels/`` the wheels Blender installs into the extension's own site-packages:
dresser itself (built here from the installed package's files) and its dependencies for each platform asked for, from
pip (``pip download``, binary wheels only, for Blender's CPython 3.11), or offline the fitting wheels of a folder
(``wheels_from``: every dependency must be there, e.g. a folder an earlier ``pip download`` filled).
numpy is not bundled: Blender brings its own (1.26.4 in Blender 5.0), and the other wheels are resolved against that
version so they work with it.

Deterministic: the same wheels give the same zip bytes (entries sorted, fixed timestamps).
"""

from __future__ import annotations

import base64
import hashlib
import importlib.metadata
import io
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from ..errors import DresserError, OutputError, ValidationError

#: Blender's Python and numpy: Blender 5.0 bundles CPython 3.11 and numpy 1.26.4 (the bpy 5.0.1 wheel pins the same)
BLENDER_PYTHON = "3.11"
BLENDER_NUMPY = "1.26.4"
BLENDER_MIN = "4.2.0"

#: Blender's platform names and the wheel platform tags pip may pick for each
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_14_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"),
    "macos-x64": ("macosx_10_15_x86_64", "macosx_10_14_x86_64", "macosx_10_9_x86_64"),
}

_STAMP = (1980, 1, 1, 0, 0, 0)

INIT = '''"""dresser as a Blender extension: hair retargeting and garment transfer (View3D > Sidebar > Dresser).

The library comes from the wheels of this extension; see dresser.blender."""


def register():
    from dresser.blender import register as _register

    _register()


def unregister():
    from dresser.blender import unregister as _unregister

    _unregister()
'''


def current_platform():
    machine = __import__("platform").machine().lower()
    arm = machine in ("arm64", "aarch64")
    if sys.platform.startswith("linux"):
        return "linux-arm64" if arm else "linux-x64"
    if sys.platform == "darwin":
        return "macos-arm64" if arm else "macos-x64"
    if sys.platform == "win32":
        return "windows-x64"
    return sys.platform


def requirements():
    """dresser's own dependencies (no extras), numpy left out (Blender has it)."""
    reqs = importlib.metadata.requires("dresser") or []
    out = [r for r in reqs if "extra ==" not in r]
    return [r for r in out if _dist_name(r) != "numpy"]


def _pip_download(dest, platform):
    with tempfile.TemporaryDirectory() as tmp:
        constraints = Path(tmp) / "constraints.txt"
        constraints.write_text(f"numpy=={BLENDER_NUMPY}\n")
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
               "--only-binary=:all:", "--python-version", BLENDER_PYTHON, "--implementation", "cp",
               "--abi", "cp" + BLENDER_PYTHON.replace(".", ""), "--abi", "abi3", "--abi", "none", "-d", str(dest),
               "-c", str(constraints)]
        for tag in PLATFORMS[platform] + ("any",):
            cmd += ["--platform", tag]
        proc = subprocess.run(cmd + requirements(), capture_output=True, text=True)
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["pip failed"])[-1]
            raise DresserError(f"could not get the wheels for {platform}: {last}")


def _dist_name(req):
    return re.split(r"[ <>=!~;\[(]", req, maxsplit=1)[0].lower().replace("-", "_")


def _fits(wheel, platform):
    """Whether a wheel file name fits Blender's CPython 3.11 on ``platform`` (by its tags)."""
    parts = wheel[:-4].split("-")
    if len(parts) < 5:
        return False
    py, abi, plat = parts[-3].split("."), parts[-2].split("."), parts[-1].split(".")
    cp = "cp" + BLENDER_PYTHON.replace(".", "")
    if not (cp in py or "py3" in py or any(a == "abi3" for a in abi)):
        return False
    if "any" in plat:
        return True
    arch = {"linux-x64": ("manylinux", "_x86_64"), "windows-x64": ("win", "_amd64"),
            "macos-arm64": ("macosx", "_arm64"), "macos-x64": ("macosx", "_x86_64")}[platform]
    return any(t.startswith(arch[0]) and (t.endswith(arch[1]) or (platform.startswith("macos")
                                                                 and t.endswith("_universal2"))) for t in plat)


def _from_folder(dest, platform, folder):
    """The wheels of ``folder`` that fit ``platform`` (numpy left out), copied to ``dest``; every dependency must be
    there (the folder is what gets bundled: no resolution offline)."""
    import shutil

    folder = Path(folder)
    if not folder.is_dir():
        raise DresserError(f"--wheels {folder}: not a folder")
    fitting = sorted(w.name for w in folder.glob("*.whl") if _fits(w.name, platform))
    have = {w.split("-")[0].lower() for w in fitting}
    missing = [_dist_name(r) for r in requirements() if _dist_name(r) not in have]
    if missing:
        raise DresserError(f"--wheels {folder}: no wheel of {missing[0]} for {platform} (CPython {BLENDER_PYTHON})")
    for name in fitting:
        shutil.copyfile(folder / name, dest / name)


def _record_line(name, data):
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def dresser_wheel():
    """(file name, bytes) of a wheel of the installed dresser package: its files as installed, py3-none-any."""
    import dresser

    version = dresser.__version__
    root = Path(dresser.__file__).parent
    files = sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts and
                   p.suffix not in (".pyc", ".pyo"))
    dist = f"dresser-{version}.dist-info"
    entries = [(f"dresser/{p.relative_to(root).as_posix()}", p.read_bytes()) for p in files]
    entries.append((f"{dist}/METADATA", f"Metadata-Version: 2.1\nName: dresser\nVersion: {version}\n".encode()))
    entries.append((f"{dist}/WHEEL", b"Wheel-Version: 1.0\nGenerator: dresser\nRoot-Is-Purelib: true\n"
                                     b"Tag: py3-none-any\n"))
    record = "\n".join(_record_line(n, d) for n, d in entries) + f"\n{dist}/RECORD,,\n"
    entries.append((f"{dist}/RECORD", record.encode()))
    return f"dresser-{version}-py3-none-any.whl", _zip_bytes(entries)


def _zip_bytes(entries):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries:
            info = zipfile.ZipInfo(name, _STAMP)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, data)
    return buf.getvalue()


def manifest(wheels, platforms):
    import dresser

    lines = [
        'schema_version = "1.0.0"',
        'id = "dresser"',
        f'version = "{dresser.__version__}"',
        'name = "Dresser"',
        'tagline = "Retarget hair and transfer garments onto other characters"',
        'maintainer = "dresser developers"',
        'type = "add-on"',
        'tags = ["Mesh", "Rigging", "Import-Export"]',
        f'blender_version_min = "{BLENDER_MIN}"',
        'license = ["SPDX:MIT"]',
        "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
        "wheels = [",
        *[f'  "./wheels/{w}",' for w in wheels],
        "]",
    ]
    return "\n".join(lines) + "\n"


def build(out, platforms=None, wheels_from=None, inputs=()):
    """Write the extension zip to ``out`` (atomically). Returns the list of bundled wheel file names."""
    from ..io.common import atomic_path, check_output

    out = Path(out)
    if out.suffix.lower() != ".zip":
        raise OutputError(f"{out}: a Blender extension is a .zip file")
    check_output(out, inputs)
    given = bool(platforms)
    platforms = list(platforms or [current_platform()])
    bad = [p for p in platforms if p not in PLATFORMS]
    if bad:
        what = f"--platform {bad[0]}: not" if given else f"this machine's platform, {bad[0]}, is not"
        raise ValidationError(f"{what} a Blender platform dresser can bundle wheels for; use "
                              f"{'one of ' if given else '--platform with one of '}{', '.join(PLATFORMS)}")
    wheels = {}
    with tempfile.TemporaryDirectory() as tmp:
        for platform in platforms:
            dest = Path(tmp) / platform
            dest.mkdir()
            if wheels_from is None:
                _pip_download(dest, platform)
            else:
                _from_folder(dest, platform, wheels_from)
            for w in sorted(dest.glob("*.whl")):
                if not w.name.lower().startswith("numpy-"):
                    wheels[w.name] = w.read_bytes()
    name, data = dresser_wheel()
    wheels[name] = data
    names = sorted(wheels)
    entries = [("__init__.py", INIT.encode()), ("blender_manifest.toml", manifest(names, platforms).encode())]
    entries += [(f"wheels/{n}", wheels[n]) for n in names]
    with atomic_path(out, inputs) as tmp:
        Path(tmp).write_bytes(_zip_bytes(entries))
    return names
