"""Build the project's FMUs with pythonfmu, then install the C gateway as their binary."""

from __future__ import annotations

import hashlib
import json
import shutil
import site
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path

import fmus
from fmus.common.environment import ENVIRONMENT_FILE
from fmus.common.slave import BUILD_FILE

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
    """What fixes an FMU's interface at build time: n agents and K profile points."""

    n_agents: int = 2
    profile_points: int = 101

    def __post_init__(self) -> None:
        if int(self.n_agents) != self.n_agents or not 1 <= self.n_agents <= 64:
            raise BuildError(f"--agents = {self.n_agents}: the number of agents must be 1..64")
        if int(self.profile_points) != self.profile_points or not 1 <= self.profile_points <= 2000:
            raise BuildError(f"--profile-points = {self.profile_points}: K must be 1..2000")


def _package_files() -> list[Path]:
    return sorted(p for p in FMUS_DIR.rglob("*") if p.is_file() and "__pycache__" not in p.parts)


def build_key(model: str, options: BuildOptions) -> str:
    """A hash of every source file of the FMU package, the build options and the Python."""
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
    return h.hexdigest()[:16]


def _environment_files(stage: Path) -> list[Path]:
    """resources/dps_environment.json (this environment's site directories, for sys.path) and
    resources/requirements.txt (numpy and scipy, for `pythonfmu deploy` on another machine).
    resources/dps_python.txt (which Python the runtime uses) is written by install_gateway."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    libpython = Path(libdir) / soname
    if not (sysconfig.get_config_var("Py_ENABLE_SHARED") and libpython.is_file()):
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
    import scipy

    req = stage / "requirements.txt"
    req.write_text(f"numpy=={numpy.__version__}\nscipy=={scipy.__version__}\n", encoding="utf-8")
    return [env, req]


def build_fmu(model: str, options: BuildOptions, out_dir: Path, *, force: bool = False) -> Path:
    """Build fmus/<model> into out_dir/<ModelClass>.fmu; skip when its build key is unchanged."""
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError as exc:
        raise BuildError(f"pythonfmu is not installed ({exc}); run `make venv` first") from exc
    from orchestrator.fmu.gateway import GatewayBuildError, install_gateway

    if model not in MODELS:
        raise BuildError(f"unknown model {model!r}; known models: {', '.join(MODELS)}")
    script_name, class_name = MODELS[model]
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = out_dir / f"{class_name}.fmu"
    key = build_key(model, options)
    key_file = out_dir / f"{class_name}.buildkey"
    if not force and fmu_path.is_file() and key_file.is_file() and key_file.read_text() == key:
        return fmu_path

    with tempfile.TemporaryDirectory(prefix=f"dps_build_{model}_") as tmp:
        stage = Path(tmp)
        pkg = stage / "fmus"
        shutil.copytree(FMUS_DIR, pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        script = stage / script_name
        shutil.copy2(FMUS_DIR / model / script_name, script)
        env_files = _environment_files(stage)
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
                needsExecutionTool=True,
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
        tmp_target = fmu_path.with_suffix(".fmu.tmp")
        shutil.copy2(built, tmp_target)
        tmp_target.replace(fmu_path)
    key_file.write_text(key)
    return fmu_path
