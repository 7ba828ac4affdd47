"""Build the plant FMU ``ElectroPneumaticPlant.fmu`` reproducibly, and rebuild it when stale.

    build_fmu(out=DEFAULT_FMU_PATH) -> Path    always (re)builds
    ensure_fmu(path=DEFAULT_FMU_PATH) -> Path  builds when missing or when the plant sources changed
    python -m plant_fmu.build [--out PATH] [--if-stale]

How: the FMU script (``fmu_slave.py``) and the physics modules plus ``data/`` are staged under
names unique to the source hash (``epplant_<hash10>.py`` and package ``epplant_<hash10>_core``),
pythonfmu's builder runs in a child process (so nothing it imports stays in this process), and the
zip is then rewritten deterministically: sorted entries, fixed timestamps and permissions, a GUID
derived from the source hash and no generation date. Same sources give the same bytes. The
source hash is stored in the FMU as ``resources/plant_source_hash.txt``; ``ensure_fmu`` compares it.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path

DEFAULT_FMU_PATH = Path("build/ElectroPneumaticPlant.fmu")
MODEL_NAME = "ElectroPneumaticPlant"
HASH_ENTRY = "resources/plant_source_hash.txt"

_PKG = Path(__file__).resolve().parent
#: the physics modules copied into the FMU (its core package), plus the data folder
CORE_MODULES = ("_jit.py", "parameters.py", "flow_table.py", "valve.py", "chamber.py", "mechanics.py",
                "integrator.py")
SCRIPT = "fmu_slave.py"
DATA_FILES = ("data/valve_flow_table.csv",)


def source_files() -> list[Path]:
    """Every file whose content defines the FMU (hashed for staleness)."""
    return ([_PKG / m for m in CORE_MODULES] + [_PKG / SCRIPT] + [_PKG / d for d in DATA_FILES]
            + [_PKG / "build.py"])


def source_hash() -> str:
    """sha256 over the plant sources, the data and the pythonfmu version."""
    import pythonfmu

    h = hashlib.sha256()
    h.update(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for f in source_files():
        h.update(f.relative_to(_PKG).as_posix().encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    return h.hexdigest()


def fmu_source_hash(path: Path | str) -> str | None:
    """The source hash recorded in an FMU, or None if absent/unreadable."""
    try:
        with zipfile.ZipFile(path) as z:
            return z.read(HASH_ENTRY).decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def _stage(stage: Path, tag: str, digest: str) -> tuple[Path, Path]:
    script = stage / f"epplant_{tag}.py"
    core = stage / f"epplant_{tag}_core"
    (core / "data").mkdir(parents=True)
    shutil.copyfile(_PKG / SCRIPT, script)
    for m in CORE_MODULES:
        shutil.copyfile(_PKG / m, core / m)
    for d in DATA_FILES:
        shutil.copyfile(_PKG / d, core / d)
    (core / "__init__.py").write_text(
        '"""Physics core of the ElectroPneumaticPlant FMU (a copy of plant_fmu\'s modules)."""\n'
        f'SOURCE_HASH = "{digest}"\n')
    # output start values for the default parameters, computed with the plant itself
    from .integrator import OUTPUT_NAMES, Plant

    out = Plant().out
    (core / "initial_outputs.json").write_text(
        json.dumps({n: float(v) for n, v in zip(OUTPUT_NAMES, out)}, indent=1, sort_keys=True) + "\n")
    return script, core


_CHILD = r"""
import json, sys
from pythonfmu.builder import FmuBuilder
a = json.loads(sys.argv[1])
FmuBuilder.build_FMU(a["script"], dest=a["dest"], project_files=[a["core"]],
                     canGetAndSetFMUstate=True, canSerializeFMUstate=True, needsExecutionTool=False)
"""


def _normalise(raw: Path, out: Path, digest: str) -> None:
    """Rewrite the zip deterministically and record the source hash."""
    guid = "{" + str(uuid.UUID(digest[:32])) + "}"
    with zipfile.ZipFile(raw) as zin:
        entries = {n: zin.read(n) for n in zin.namelist() if not n.endswith("/")}
    md = entries["modelDescription.xml"].decode("utf-8")
    md = re.sub(r'guid="[^"]*"', f'guid="{guid}"', md, count=1)
    md = re.sub(r'\s+generationDateAndTime="[^"]*"', "", md, count=1)
    entries["modelDescription.xml"] = md.encode("utf-8")
    entries[HASH_ENTRY] = (digest + "\n").encode()
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    with zipfile.ZipFile(tmp, "w") as zout:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            mode = 0o755 if name.endswith((".so", ".dll", ".dylib")) else 0o644
            info.external_attr = (0o100000 | mode) << 16
            zout.writestr(info, entries[name], compresslevel=9)
    os.replace(tmp, out)


def build_fmu(out: Path | str = DEFAULT_FMU_PATH) -> Path:
    """Build the plant FMU at ``out`` (always rebuilds). Returns the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    digest = source_hash()
    tag = digest[:10]
    with tempfile.TemporaryDirectory(prefix="epplant_build_") as td:
        td = Path(td)
        stage = td / "stage"
        stage.mkdir()
        script, core = _stage(stage, tag, digest)
        dest = td / "dist" / f"{MODEL_NAME}.fmu"
        dest.parent.mkdir()
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        arg = json.dumps({"script": str(script), "core": str(core), "dest": str(dest)})
        proc = subprocess.run([sys.executable, "-c", _CHILD, arg], cwd=td, env=env,
                              capture_output=True, text=True)
        if proc.returncode != 0 or not dest.exists():
            raise RuntimeError(f"pythonfmu build failed (exit {proc.returncode}):\n{proc.stderr[-4000:]}")
        _normalise(dest, out, digest)
    return out


def ensure_fmu(path: Path | str = DEFAULT_FMU_PATH) -> Path:
    """Return ``path``, building the FMU first if it is missing or its sources changed."""
    path = Path(path)
    if not path.exists() or fmu_source_hash(path) != source_hash():
        build_fmu(path)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Build the ElectroPneumaticPlant FMU.")
    ap.add_argument("--out", type=Path, default=DEFAULT_FMU_PATH)
    ap.add_argument("--if-stale", action="store_true", help="only build when missing or stale")
    args = ap.parse_args(argv)
    path = ensure_fmu(args.out) if args.if_stale else build_fmu(args.out)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    print(f"{path}  sha256 {digest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
