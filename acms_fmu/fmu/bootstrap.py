"""Start-up of an ACMS FMU in any FMI host: the first code an FMU runs.

``acms build-fmus`` copies this file into each FMU's resources (as
``acms_fmu_bootstrap_<digest>.py``) and the FMU's entry script calls :func:`start`. It
uses the standard library only, since it runs before the right site-packages are on
``sys.path``. It deals with what a plain C host (FMU Compliance Checker, fmusim, any FMI
tool: no Python of its own, the FMU binary loaded with ``RTLD_LOCAL``) leaves to chance:

1. libpython's symbols are made global, so that CPython's extension modules (``math``,
   numpy's) can bind to them;
2. the Python the FMU was built with is put first on ``sys.path`` (standard library and
   site-packages recorded at build time in ``python_env.json``); where that Python is
   not on this machine, the host machine's own Python stays as it is;
3. the packages the model needs are checked, and a missing one refuses the instance
   with a message naming it and how to install it (``fmi2Instantiate`` returns NULL);
4. the FMU runs its own bundled sources (package ``acms_fmu_<digest>``), whatever
   ``acms_fmu`` the host has imported or installed, unless that one has identical
   sources;
5. pythonfmu 0.7's exit crash is defused (see :func:`defuse_exit_crash`).

In a Python host (fmpy, libcosimpy, ecospy) steps 1 and 2 do nothing: the host's
interpreter and packages are the host's business.
"""

from __future__ import annotations

# Only builtin modules at the top: until select_python() has run, an import may come
# from another installation's standard library, and extension modules cannot load.
import os
import sys

PYTHON_ENV_FILE = "python_env.txt"  # written into resources/ by the build: key=value lines
REQUIRED_PACKAGES = ("numpy", "scipy", "numba")  # what the model imports besides the stdlib
UNUSED_DAYS = 30  # staged bundles of other source versions unused this long are removed
#: The modification time of every staged source file (1980-01-01, the zip format's epoch).
#: numba keys its cache index on the source file's (mtime, size), not its path: with one
#: fixed time the compiled code an FMU ships (``resources/<bundle>/**/__pycache__``,
#: compiled by the build in a staging of its own) is valid in every staging of that bundle.
BUNDLE_MTIME = 315532800

# The package files an FMU bundles: the model, actuation, control, trajectories and the
# slaves. The CLI, master, reporting and build code stay out (they need matplotlib, fmpy).
RUNTIME_FILES = (
    "__init__.py",
    "names.py",
    "validation.py",
    "model/__init__.py",
    "model/params.py",
    "model/kinematics.py",
    "model/dynamics.py",
    "model/actuation.py",
    "model/rotor_geometry.py",
    "model/integrators.py",
    "model/plant.py",
    "model/arm_modes.py",
    "model/modal_dynamics.py",
    "model/compiled_cache.py",
    "model/toml_format.py",
    "model/stops.py",
    "model/factory.py",
    "model/angles.py",
    "model/kernels/__init__.py",
    "model/kernels/layout.py",
    "model/kernels/linalg.py",
    "model/kernels/attitude.py",
    "model/kernels/section.py",
    "model/kernels/rigid.py",
    "model/kernels/forces.py",
    "model/kernels/rotors.py",
    "model/kernels/aero.py",
    "model/kernels/contact.py",
    "model/kernels/step.py",
    "model/kernels/outputs.py",
    "model/kernels/modal.py",
    "model/kernels/genalpha.py",
    "model/kernels/modal_step.py",
    "control/__init__.py",
    "control/allocation.py",
    "control/allocation_kernels.py",
    "control/asmc_kernels.py",
    "control/asmc.py",
    "control/trajectories.py",
    "control/interfaces.py",
    "control/watchdog.py",
    "fmu/__init__.py",
    "fmu/base.py",
    "fmu/variables.py",
    "fmu/parameters.py",
    "fmu/plant.py",
    "fmu/controller.py",
    "fmu/reference.py",
    "fmu/bootstrap.py",
    "fmu/plugin.py",
)


class StartupError(ImportError):
    """The FMU cannot run in this process; the message says what is missing and how to fix it."""


def runtime_hash(package_dir) -> str:
    """16 hex digits over the runtime files of an acms_fmu package directory."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    for rel in RUNTIME_FILES:
        h.update(rel.encode() + b"\0" + (Path(package_dir) / rel).read_bytes() + b"\0")
    return h.hexdigest()[:16]


def bundle_package(digest: str) -> str:
    """The import name of a bundle: unique per source version, so that FMUs of different
    versions (and the host's own acms_fmu) can share one interpreter."""
    return f"acms_fmu_{digest}"


def record_build_python() -> dict:
    """What the build's Python is, for :func:`select_python` on the host."""
    import sysconfig
    from pathlib import Path

    shared_lib = ""
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    if libdir and soname and (Path(libdir) / soname).exists():
        shared_lib = str((Path(libdir) / soname).resolve())
    stdlib = {os.path.realpath(sysconfig.get_path(k)) for k in ("stdlib", "platstdlib")}
    paths = [p for p in sys.path if p and os.path.isabs(p) and os.path.exists(p)]
    return {
        "version": f"{sys.version_info.major}.{sys.version_info.minor}",
        "implementation": sys.implementation.name,
        "executable": sys.executable,
        "prefix": sys.prefix,
        "base_prefix": sys.base_prefix,
        "libpython": shared_lib,
        "soname": soname or "",
        # the interpreter's path in order: standard library first, then site-packages
        "stdlib": [p for p in paths if os.path.realpath(p) in stdlib or "lib-dynload" in p or p.endswith(".zip")],
        "site_packages": [p for p in paths if "site-packages" in p or "dist-packages" in p],
    }


def format_record(record: dict) -> str:
    """The record as ``key=value`` lines, lists joined by os.pathsep: readable before
    any module beyond the builtins can be imported."""
    return "".join(f"{k}={os.pathsep.join(v) if isinstance(v, list) else v}\n" for k, v in record.items())


def parse_record(text: str) -> dict:
    record = {}
    for line in text.splitlines():
        key, _, value = line.partition("=")
        record[key] = [p for p in value.split(os.pathsep) if p] if key in ("stdlib", "site_packages") else value
    return record


def embedded_by_fmu() -> bool:
    """True when no Python program runs this process: pythonfmu's binary started the
    interpreter itself (a C host). A Python host always has a command line."""
    return not getattr(sys, "orig_argv", [None])


def make_libpython_global() -> str:
    """Re-open the libpython this process mapped with RTLD_GLOBAL (the host loaded it,
    as a dependency of the FMU binary, with RTLD_LOCAL). ctypes cannot load before this,
    so the import machinery's own dlopen does it: its flags are ``sys.setdlopenflags``'s,
    and the missing ``PyInit_`` function only makes it raise after the library is open."""
    import _imp
    from importlib.machinery import ModuleSpec

    path = next((p for p in _mapped_files() if os.path.basename(p).startswith("libpython")), "")
    if not path:
        return ""
    flags = sys.getdlopenflags()
    sys.setdlopenflags(os.RTLD_NOW | os.RTLD_GLOBAL)
    try:
        _imp.create_dynamic(ModuleSpec("_acms_fmu_libpython", None, origin=path))
    except ImportError:
        pass  # expected: libpython has no PyInit_ function, and is now global
    finally:
        sys.setdlopenflags(flags)
    return path


def select_python(record: dict) -> str:
    """Put the build's Python (recorded) first on sys.path when it exists on this machine;
    otherwise keep the path this interpreter found itself. Returns a line for the log."""
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    dirs = [p for p in record.get("stdlib", []) + record.get("site_packages", []) if os.path.exists(p)]
    if record.get("version") == here and dirs and all(os.path.exists(p) for p in record.get("stdlib", [])):
        rest = [p for p in sys.path if p not in dirs]
        # keep the FMU's own resources (pythonfmu put them first) in front
        front = [p for p in rest if p.endswith("resources")]
        sys.path[:] = front + dirs + [p for p in rest if p not in front]
        import site

        for sp in record.get("site_packages", []):
            if os.path.isdir(sp):
                site.addsitedir(sp)  # .pth files (the directory itself is already in place)
        sys.prefix, sys.exec_prefix = record["prefix"], record["prefix"]
        sys.base_prefix, sys.base_exec_prefix = record["base_prefix"], record["base_prefix"]
        return f"Python {sys.version.split()[0]} of the build ({record['executable']})"
    return (
        f"Python {sys.version.split()[0]} at {sys.prefix} (the build's, {record.get('executable')}, "
        "is not on this machine)"
    )


def check_packages(model: str, python: str) -> None:
    """Refuse to start, naming what is missing, unless every required package imports.
    ``python`` says which Python this is (select_python's line)."""
    import importlib.util

    missing = [name for name in REQUIRED_PACKAGES if importlib.util.find_spec(name) is None]
    if missing:
        raise StartupError(
            f"{model} needs {', '.join(missing)}, which {python} cannot import (sys.path: {os.pathsep.join(sys.path)}). "
            f"Install it into that Python: python{sys.version_info.major}.{sys.version_info.minor} -m pip install "
            f"{' '.join(missing)}; or point PYTHONPATH at a site-packages that has it (acms fmu-env prints one)."
        )


#: pythonfmu's binary inside an FMU built with the FMI 2.0 layer (acms_fmu/packaging/fmi2_shim.c,
#: which opens it by this name): the layer is ``<model>.so``, pythonfmu's library lies beside it
PYTHONFMU_LIBRARY = "pythonfmu-export.so"


def defuse_exit_crash(model: str) -> bool:
    """pythonfmu 0.7's binary keeps its interpreter state in a static shared_ptr that a
    static destructor frees at exit or unload, after which the library's unload hook
    (``finalizePythonInterpreter``) writes to it: glibc then aborts (``free(): corrupted
    unsorted chunks``). Registering that same function with ``__cxa_atexit`` now, after the
    library's static constructors, makes it run first; the library is pinned
    (RTLD_NODELETE) so the registered function stays mapped until exit, and a host that
    unloads and reloads the FMU keeps one interpreter. Once per loaded binary (``<model>.so``,
    or :data:`PYTHONFMU_LIBRARY` behind the FMI 2.0 layer)."""
    if not sys.platform.startswith("linux"):
        return False  # Windows finalizes in DllMain, before the static destructors
    import ctypes

    done = _registered_binaries()
    for path in _mapped_files():
        if os.path.basename(path) not in (f"{model}.so", PYTHONFMU_LIBRARY) or path in done:
            continue
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOW | os.RTLD_NOLOAD | os.RTLD_NODELETE)
            finalize = ctypes.cast(lib.finalizePythonInterpreter, ctypes.c_void_p)
        except (OSError, AttributeError):
            continue
        libc = ctypes.CDLL(None)
        libc.__cxa_atexit.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
        libc.__cxa_atexit(finalize, None, None)
        done.add(path)
    return bool(done)


def stage_bundle(resources, digest: str):
    """The directory to import the bundle from: a copy under ``$ACMS_FMU_CACHE`` (default
    ``~/.cache/acms-fmu``), once per source hash, so that numba's compiled-code cache
    outlives the FMU's extraction; the FMU's resources themselves where that is not
    writable."""
    import shutil

    package = bundle_package(digest)
    cache = cache_root()
    root = cache / digest
    try:
        if not (root / package / "__init__.py").is_file():
            tmp = cache / f"{digest}.tmp{os.getpid()}"
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(resources / package, tmp / package)
            for source in (tmp / package).rglob("*.py"):
                os.utime(source, (BUNDLE_MTIME, BUNDLE_MTIME))
            try:
                tmp.rename(root)
            except OSError:  # another process staged it first
                shutil.rmtree(tmp, ignore_errors=True)
        os.utime(root)  # marks it used
    except OSError:
        return resources  # read-only home: import in place (numba then compiles per extraction)
    try:
        _prune(cache, digest)
    except OSError:
        pass  # a shared, read-only cache: it is not ours to tidy
    return root


def cache_root():
    """Where bundles are staged: ``$ACMS_FMU_CACHE``, default ``~/.cache/acms-fmu``."""
    from pathlib import Path

    return Path(os.environ.get("ACMS_FMU_CACHE", Path.home() / ".cache" / "acms-fmu"))


def start(entry_file: str, model: str, digest: str) -> tuple[str, str]:
    """Prepare this process for the FMU ``model`` with bundled sources ``digest``.

    Returns (the name of the package to import the slaves from, a report for the FMI log).
    Raises StartupError when the FMU cannot run here; pythonfmu then makes
    ``fmi2Instantiate`` return NULL and logs the message.
    """
    resources = os.path.dirname(os.path.realpath(entry_file))
    state = _state()
    if digest in state:
        defuse_exit_crash(model)  # every binary of this digest (plant, controller, ...) needs it
        return state[digest]
    notes = []
    if embedded_by_fmu():
        lib = make_libpython_global()
        with open(os.path.join(resources, PYTHON_ENV_FILE)) as f:
            record = parse_record(f.read())
        notes.append(select_python(record) + (f", {lib}" if lib else ""))
    else:
        notes.append(f"Python {sys.version.split()[0]} of the host process ({sys.executable})")
    from pathlib import Path

    resources = Path(resources)
    check_packages(model, notes[0])
    if defuse_exit_crash(model):
        notes.append("exit handler registered")
    host = sys.modules.get("acms_fmu")
    host_dir = Path(host.__file__).parent if host is not None and getattr(host, "__file__", None) else None
    if host_dir is not None and _same_sources(host_dir, digest):
        package = "acms_fmu"
        notes.append(f"sources {digest}: the host's identical acms_fmu ({host_dir})")
    else:
        root = stage_bundle(resources, digest)
        if str(root) not in sys.path:
            sys.path.insert(0, str(root))
        package = bundle_package(digest)
        notes.append(f"sources {digest}: this FMU's bundle ({root / package})")
    state[digest] = (package, f"{model}: " + "; ".join(notes))
    return state[digest]


def _same_sources(package_dir, digest: str) -> bool:
    try:
        return runtime_hash(package_dir) == digest
    except OSError:
        return False


def _state() -> dict:
    """Start-up results in this process, per source digest (kept in this module)."""
    return sys.modules[__name__].__dict__.setdefault("_STARTED", {})


def _registered_binaries() -> set:
    holder = sys.modules.setdefault("_acms_fmu_exit_handlers", type(sys)("_acms_fmu_exit_handlers"))
    if not hasattr(holder, "paths"):
        holder.paths = set()
    return holder.paths


def _mapped_files() -> list[str]:
    """Shared objects mapped into this process, from /proc/self/maps (Linux)."""
    try:
        with open("/proc/self/maps") as f:
            paths = [line.split(None, 5)[5].strip() for line in f if len(line.split(None, 5)) == 6]
    except OSError:
        return []
    return list(dict.fromkeys(p for p in paths if p.startswith("/") and ".so" in os.path.basename(p)))


def _prune(cache, current: str) -> None:
    """Remove other versions' staged bundles (a few MB each) not used for UNUSED_DAYS."""
    import shutil
    import string
    import time

    cutoff = time.time() - UNUSED_DAYS * 86400
    for d in cache.iterdir():
        stem = d.name.split(".")[0]  # a digest, or a digest.tmpPID left by an interrupted staging
        ours = len(stem) == 16 and set(stem) <= set(string.hexdigits) and d.is_dir()
        if ours and d.name != current and d.stat().st_mtime < cutoff:
            shutil.rmtree(d, ignore_errors=True)
