"""Build the project's FMUs with pythonfmu, then install the C gateway as their binary."""

from __future__ import annotations

import hashlib
import json
import shutil
import site
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import fmus
from fmus.common.environment import ENVIRONMENT_FILE
from fmus.common.slave import BUILD_FILE
from orchestrator.files import atomic_path
from orchestrator.fmu.gateway import PYTHON_FILE

FMUS_DIR = Path(fmus.__file__).resolve().parent

#: model → (its FMU script in fmus/<model>/, the FMU class = modelIdentifier)
MODELS = {
    "plant": ("dps_plant_fmu.py", "DpsPlant"),
    "agents": ("dps_agents_fmu.py", "DpsAgents"),
}

#: Models whose inputs accept first derivatives (fmi2SetRealInputDerivatives).
INTERPOLATING = ("plant", "agents")


class BuildError(RuntimeError):
    """An FMU could not be built; the message carries the underlying tool's own words."""


@dataclass(frozen=True)
class BuildOptions:
    """What fixes an FMU at build time: n agents and K profile points (its interface), and
    whether it carries its own Python (`standalone`: orchestrator/fmu/standalone.py)."""

    n_agents: int = 2
    profile_points: int = 101
    standalone: bool = False

    def __post_init__(self) -> None:
        if int(self.n_agents) != self.n_agents or not 1 <= self.n_agents <= 64:
            raise BuildError(f"--agents = {self.n_agents}: the number of agents must be 1..64")
        if int(self.profile_points) != self.profile_points or not 1 <= self.profile_points <= 2000:
            raise BuildError(f"--profile-points = {self.profile_points}: K must be 1..2000")


#: The folder standalone FMUs are built into, beside the default ones.
STANDALONE_FOLDER = "standalone"


def fmu_folder(root: Path, options: BuildOptions) -> Path:
    """Where FMUs of these options go under `root`: root itself for the default sizes, else
    root/n<n>_K<K>; standalone FMUs in its `standalone` folder (same file names, so they never
    replace the default ones)."""
    base = BuildOptions()
    same = (options.n_agents, options.profile_points) == (base.n_agents, base.profile_points)
    out = root if same else root / f"n{options.n_agents}_K{options.profile_points}"
    return out / STANDALONE_FOLDER if options.standalone else out


#: The standalone build's own sources (what it bundles depends on them too).
STANDALONE_SOURCES = tuple(
    Path(__file__).with_name(name) for name in ("standalone.py", "trace_driver.py", "elf.py")
)


def _package_files() -> list[Path]:
    return sorted(p for p in FMUS_DIR.rglob("*") if p.is_file() and "__pycache__" not in p.parts)


def _installed() -> list[str]:
    """Every distribution of this environment with its version (a standalone FMU copies some)."""
    return sorted({f"{d.metadata['Name']}=={d.version}" for d in metadata.distributions()})


def build_key(model: str, options: BuildOptions) -> str:
    """A hash of every source file of the FMU package, the build options and the Python (for a
    standalone FMU also the bundler's sources and the installed distributions' versions)."""
    h = hashlib.sha256()
    # The FMUs record this environment (see _environment_files): another venv is another build.
    h.update(
        json.dumps(
            [model, options.n_agents, options.profile_points, sys.prefix, sys.version]
        ).encode()
    )
    for p in _package_files():
        h.update(str(p.relative_to(FMUS_DIR)).encode())
        h.update(p.read_bytes())
    if options.standalone:
        h.update(json.dumps(["standalone", *_installed()]).encode())
        for p in STANDALONE_SOURCES:
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _environment_files(stage: Path) -> list[Path]:
    """resources/dps_environment.json (this environment's site directories, for sys.path) and
    resources/requirements.txt (numpy, the one package the runtime imports, for `pythonfmu deploy`
    on another machine).
    resources/dps_python.txt (which Python the runtime uses) is written by install_gateway."""
    from orchestrator.fmu.gateway import libpython_path

    if libpython_path() is None:
        raise BuildError(
            f"this Python ({sys.executable}) has no shared libpython, so C hosts could not run "
            "the FMUs; use a Python built with --enable-shared (Debian's, or pyenv's with "
            "PYTHON_CONFIGURE_OPTS=--enable-shared)"
        )
    sites = [
        *site.getsitepackages(),
        *([site.getusersitepackages()] if site.ENABLE_USER_SITE else []),
    ]
    env = stage / ENVIRONMENT_FILE
    env.write_text(
        json.dumps({"python": sys.executable, "version": sys.version, "site": sites}, indent=2),
        encoding="utf-8",
    )
    # `pythonfmu deploy` installs resources/requirements.txt into the Python it runs in.
    import numpy

    req = stage / "requirements.txt"
    req.write_text(f"numpy=={numpy.__version__}\n", encoding="utf-8")
    return [env, req]


@dataclass(frozen=True)
class FmuReport:
    """What a build produced: the FMU, its sizes and how long its build took."""

    path: Path
    standalone: bool
    zipped_bytes: int
    unpacked_bytes: int
    #: the wall time of the build that made this FMU (an unchanged one is not rebuilt)
    build_seconds: float
    #: True when this call built it, False when its key was unchanged
    built_now: bool


def _info_file(out_dir: Path, class_name: str) -> Path:
    return out_dir / f"{class_name}.build.json"


def _read_info(path: Path) -> dict:
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


def fmu_report(fmu: Path, *, built_now: bool = False) -> FmuReport:
    """The report of a built FMU (its build record is `<ModelClass>.build.json` beside it)."""
    fmu = Path(fmu)
    info = _read_info(_info_file(fmu.parent, fmu.stem))
    with zipfile.ZipFile(fmu) as z:
        unpacked = sum(i.file_size for i in z.infolist())
        text = z.read(PYTHON_FILE).decode() if PYTHON_FILE in z.namelist() else ""
    return FmuReport(
        path=fmu,
        standalone="standalone=1" in text.splitlines(),
        zipped_bytes=fmu.stat().st_size,
        unpacked_bytes=unpacked,
        build_seconds=float(info.get("seconds", float("nan"))),
        built_now=built_now,
    )


def build_fmu(model: str, options: BuildOptions, out_dir: Path, *, force: bool = False) -> Path:
    """Build fmus/<model> into out_dir/<ModelClass>.fmu; skip when its build key is unchanged.

    Next to the FMU, `<ModelClass>.build.json` records the key and the build's wall time."""
    return build_fmu_report(model, options, out_dir, force=force).path


def build_fmu_report(
    model: str, options: BuildOptions, out_dir: Path, *, force: bool = False
) -> FmuReport:
    """`build_fmu`, returning the report (sizes, build time, whether it was built now)."""
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError as exc:
        raise BuildError(f"pythonfmu is not installed ({exc}); run `make venv` first") from exc
    from orchestrator.fmu.gateway import GatewayBuildError, install_gateway

    if model not in MODELS:
        raise BuildError(f"unknown model {model!r}; known models: {', '.join(MODELS)}")
    script_name, class_name = MODELS[model]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = out_dir / f"{class_name}.fmu"
    key = build_key(model, options)
    info_file = _info_file(out_dir, class_name)
    if not force and fmu_path.is_file() and _read_info(info_file).get("key") == key:
        return fmu_report(fmu_path)

    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=f"dps_build_{model}_") as tmp:
        stage = Path(tmp)
        pkg = stage / "fmus"
        shutil.copytree(FMUS_DIR, pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        script = stage / script_name
        shutil.copy2(FMUS_DIR / model / script_name, script)
        # A standalone FMU brings its packages itself: it records no build environment.
        env_files = [] if options.standalone else _environment_files(stage)
        build_file = stage / BUILD_FILE
        build_file.write_text(
            json.dumps({"n": options.n_agents, "K": options.profile_points, "key": key})
        )
        docs = stage / "documentation"
        docs.mkdir()
        readme = FMUS_DIR / model / "README.md"
        if readme.is_file():
            shutil.copy2(readme, docs / "README.md")
        dest = stage / "out"
        try:
            built = FmuBuilder.build_FMU(
                script,
                dest=dest,
                project_files=[pkg, build_file, *env_files],
                documentation_folder=docs,
                canGetAndSetFMUstate=True,
                canSerializeFMUstate=True,
                # A standalone FMU runs in any host: it needs no Python installed.
                needsExecutionTool=not options.standalone,
                canHandleVariableCommunicationStepSize=True,
                canInterpolateInputs=model in INTERPOLATING,
            )
        except Exception as exc:  # pythonfmu raises bare Exceptions and asserts
            raise BuildError(f"pythonfmu failed to build the {model} FMU: {exc}") from exc
        try:
            install_gateway(Path(built))
        except GatewayBuildError as exc:
            raise BuildError(
                f"installing the C gateway into the {model} FMU failed: {exc}"
            ) from exc
        if options.standalone:
            _make_standalone(model, options, Path(built), stage / "standalone")
        with atomic_path(fmu_path) as target:
            shutil.copyfile(built, target)
    seconds = time.perf_counter() - started
    with atomic_path(info_file) as target:
        target.write_text(
            json.dumps({"key": key, "seconds": round(seconds, 3), "standalone": options.standalone})
            + "\n",
            encoding="utf-8",
        )
    return fmu_report(fmu_path, built_now=True)


def _make_standalone(model: str, options: BuildOptions, fmu: Path, work: Path) -> None:
    """Turn the built FMU into a standalone one, in place (orchestrator/fmu/standalone.py)."""
    from fmus.common.model import Layout
    from orchestrator.fmu.extract import unpack
    from orchestrator.fmu.standalone import StandaloneError, make_standalone
    from orchestrator.run.coupling import MODEL_CLASSES, sizes_of

    layout = Layout.of(
        MODEL_CLASSES[model].variables, sizes_of(model, options.n_agents, options.profile_points)
    )
    folder = unpack(fmu, work)
    try:
        manifest = make_standalone(folder, layout)
    except StandaloneError as exc:
        raise BuildError(f"making the {model} FMU standalone failed: {exc}") from exc
    _repack(fmu, folder, added=manifest_paths(manifest))


def manifest_paths(manifest: dict) -> list[str]:
    """The FMU members a standalone build adds or replaces (paths in the FMU)."""
    from orchestrator.fmu.standalone import MANIFEST_FILE

    names = [*manifest["files"], MANIFEST_FILE, "dps_python.txt", ENVIRONMENT_FILE]
    return sorted(f"resources/{name}" for name in names)


def _repack(fmu: Path, folder: Path, added: list[str]) -> None:
    """Rewrite the FMU zip: its members as they were, then `added` from `folder` (replacing
    members of the same name), sorted, dated 1980-01-01, each with its mode."""
    from orchestrator.fmu.standalone import STDLIB_ZIP, zip_info

    replaced = set(added)
    with (
        zipfile.ZipFile(fmu) as src,
        atomic_path(fmu) as tmp,
        zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst,
    ):
        for info in src.infolist():
            if info.filename not in replaced:
                dst.writestr(info, src.read(info))
        for name in added:
            path = folder / name
            info = zip_info(name, path.stat().st_mode & 0o777)
            if name == f"resources/{STDLIB_ZIP}":
                info.compress_type = zipfile.ZIP_STORED  # a deflated zip already
            dst.writestr(info, path.read_bytes())
