"""Which vector target the lanes are compiled for on this CPU: measured once, cached, applied.

The fastest build of the lanes depends on the CPU, not only on its instruction set: on a
Skylake-SP Xeon numba's ``haswell`` target (AVX2) ran the lanes a quarter faster than the
native AVX-512 one. So the candidates this CPU can run are measured against each other:

- numba's target for this CPU (``host``) and, where the CPU has AVX2 and FMA and is not
  itself a haswell, numba's ``haswell`` target;
- vectors of each width in `soaprl.rl.simd.WIDTHS` except 16 (4 doubles = one AVX2
  register, 8 = one AVX-512 register or two AVX2 halves; 16 spilled registers, measured).

Each candidate runs in its own subprocess (``NUMBA_CPU_NAME``, ``SOAPRL_SIMD_WIDTH``: numba
caches per target, and `soaprl.rl.simd` caches other widths in their own directory, so
no compiled kernel is ever reused for the wrong candidate) on the self-test that the task
owning the lanes names (`ensure_measured`'s ``selftest``): the lanes must agree with the
single-episode kernel (steps, failure flags, returns to 1e-9) and be faster than it. The
fastest agreeing candidate wins; a target other than ``host`` only if it beats the best
``host`` candidate by `MARGIN` (the single-episode kernel's reassociated sums may
vectorize differently for another target, so results of processes before and after the
choice would differ in the last bits for nothing).

The choice is cached in a small JSON (`cache_path`), keyed by the CPU model and its
feature flags, numba's and soaprl's versions and a hash of the kernels' sources, and applied
when ``soaprl`` is imported, before numba is: it sets ``NUMBA_CPU_NAME`` and
``SOAPRL_SIMD_WIDTH`` unless they are set already (then they win, and nothing is measured).
The measurement runs on the first use of the lanes in a process (`ensure_measured`:
about 35 s with numba's cache warm, 1.5 min cold, once per key), says in one line what it
chose and why, and applies from the next process on. ``SOAPRL_SIMD_TUNE=0`` skips it (the
lanes are then only checked against the scalar kernel, as before). ``soaprl --version``
prints the cached line (`describe`).

Reading the cache imports neither numba, numpy nor (on Linux) llvmlite, so that ``import soaprl``
stays cheap; only measuring asks LLVM about the CPU.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

#: A target other than ``host`` must be this much faster than host's best (see module doc).
MARGIN = 1.05
#: Widths the check measures (16 is allowed by SOAPRL_SIMD_WIDTH, never chosen: it spills).
CANDIDATE_WIDTHS = (4, 8)
#: Environment variables that, when set, fix the target: nothing is measured or applied.
_FIXED = ("NUMBA_CPU_NAME", "SOAPRL_SIMD_WIDTH")

_applied: dict[str, str] = {}
#: Names of the variables apply_cached set, for child processes that inherit them.
_FROM_CACHE = "SOAPRL_SIMD_FROM_CACHE"


def _set_by_user(name: str) -> bool:
    inherited = os.environ.get(_FROM_CACHE, "").split(",")
    return bool(os.environ.get(name)) and name not in _applied and name not in inherited


def cache_path() -> Path:
    """The JSON of measured choices: ``$SOAPRL_SIMD_CACHE``, else the user cache directory."""
    env = os.environ.get("SOAPRL_SIMD_CACHE", "").strip()
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "soaprl" / "simd-target.json"


def _cpuinfo(field: str) -> str | None:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(field):
                return line.split(":", 1)[1].strip()
    return None


def _cpu_model() -> str:
    import platform

    return _cpuinfo("model name") or platform.processor() or platform.machine()


def _cpu_id() -> str:
    # The model and a hash of its feature flags: from /proc/cpuinfo where there is one (cheap,
    # so ``import soaprl`` does not load LLVM), else numba's name and features for the CPU.
    import hashlib

    flags = _cpuinfo("flags")
    if flags is None:
        host, features = _host()
        flags = host + " " + " ".join(sorted(features))
    return f"{_cpu_model()} | flags {hashlib.sha256(flags.encode()).hexdigest()[:12]}"


def _host() -> tuple[str, set[str]]:
    import llvmlite.binding as llvm

    features = {f[1:] for f in llvm.get_host_cpu_features().flatten().split(",") if f.startswith("+")}
    return llvm.get_host_cpu_name(), features


#: The names of the sources the candidates' figures depend on: the core's vector types and lane
#: math, and every package module of lane or episode kernels, wherever a task keeps them (their
#: hash is part of the key, so a changed kernel is measured again even before a version bump).
_KERNEL_NAMES = ("simd.py", "lane_math.py", "lanes.py", "kernels.py")


def _kernel_hash() -> str:
    import hashlib

    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(p for name in _KERNEL_NAMES for p in root.rglob(name)):
        with contextlib.suppress(OSError):
            digest.update(path.relative_to(root).as_posix().encode() + path.read_bytes())
    return digest.hexdigest()[:12]


def cpu_key() -> str:
    """What a choice is valid for: CPU model and its feature flags, numba and soaprl versions,
    and a hash of the kernels' sources."""
    from importlib.metadata import version

    from soaprl._version import __version__

    return f"{_cpu_id()} | numba {version('numba')} | soaprl {__version__} | kernels {_kernel_hash()}"


def _read() -> dict:
    try:
        data = json.loads(cache_path().read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) and data.get("format") == "soaprl-simd-target/1" else {}


def cached_choice() -> dict | None:
    """This CPU's cached choice (keys cpu_name, width, line, figures) or None."""
    choices = _read().get("choices")
    if not isinstance(choices, dict) or not choices:
        return None  # nothing measured on this machine: no need to ask LLVM about the CPU
    entry = choices.get(cpu_key())
    return entry if isinstance(entry, dict) and {"cpu_name", "width", "line"} <= entry.keys() else None


def apply_cached() -> None:
    """Set ``NUMBA_CPU_NAME`` / ``SOAPRL_SIMD_WIDTH`` from the cached choice (before numba loads).

    Does nothing when either is set already, when numba is imported already (its target is
    then fixed for the process) or when no choice is cached. Never raises: a broken cache
    only means the defaults.
    """
    if any(os.environ.get(name) for name in _FIXED) or _numba_loaded():
        return  # set by the user, or inherited from a parent that applied the cache already
    try:
        entry = cached_choice()
    except Exception:  # noqa: BLE001 (a missing llvmlite, an odd /proc: keep the defaults)
        return
    if entry is None:
        return
    if entry["cpu_name"] != "host":
        os.environ["NUMBA_CPU_NAME"] = str(entry["cpu_name"])
        _applied["NUMBA_CPU_NAME"] = str(entry["cpu_name"])
    os.environ["SOAPRL_SIMD_WIDTH"] = str(int(entry["width"]))
    _applied["SOAPRL_SIMD_WIDTH"] = str(int(entry["width"]))
    # Child processes (executor workers) inherit the variables: tell them they came from here.
    os.environ[_FROM_CACHE] = ",".join(sorted(_applied))


def _numba_loaded() -> bool:
    return "numba" in sys.modules


def chosen_width(default: int) -> int:
    """The width this process compiles its lanes for when ``SOAPRL_SIMD_WIDTH`` is unset."""
    entry = None
    with contextlib.suppress(Exception):
        entry = cached_choice()
    return int(entry["width"]) if entry is not None else default


def candidates() -> list[tuple[str, int]]:
    """(numba CPU name or ``host``, width) pairs this CPU can run."""
    host, features = _host()
    names = ["host"]
    if {"avx2", "fma"} <= features and host != "haswell":
        names.append("haswell")
    return [(name, width) for name in names for width in CANDIDATE_WIDTHS]


def measure_candidate(cpu_name: str, width: int, selftest: str, timeout: float = 900.0) -> dict:
    """Run the lanes' self-test ``selftest`` (``"module:function"``, returning (agree, t_lanes,
    t_scalar)) in a subprocess built for one candidate; its figures or an error.

    The self-test is named, not imported here: the core knows no task; the task whose lanes
    these are passes its own."""
    env = {**os.environ, "SOAPRL_SIMD_WIDTH": str(width), "SOAPRL_SIMD_TUNE": "0",
           "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    env.pop("NUMBA_CPU_NAME", None)
    env.pop(_FROM_CACHE, None)
    if cpu_name != "host":
        env["NUMBA_CPU_NAME"] = cpu_name
    code = f"from soaprl.rl.simd_target import _measure_main; _measure_main({selftest!r})"
    try:
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"no answer in {timeout:.0f} s"}
    lines = [x for x in proc.stdout.splitlines() if x.startswith("SIMD-MEASURE ")]
    if proc.returncode or not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return {"error": tail[:300]}
    return json.loads(lines[-1][len("SIMD-MEASURE "):])


def _measure_all(cands: list[tuple[str, int]], selftest: str, rounds: int = 2
                 ) -> dict[tuple[str, int], dict]:
    # Candidates in order, then in reverse order, the best time of each kept: a drift of the
    # machine's load (other jobs) then cannot favour the candidates measured first.
    runs: dict[tuple[str, int], list[dict]] = {c: [] for c in cands}
    for k in range(rounds):
        for c in cands if k % 2 == 0 else cands[::-1]:
            runs[c].append(measure_candidate(*c, selftest))
    figures = {}
    for c, got in runs.items():
        errors = [f for f in got if "error" in f]
        figures[c] = errors[0] if errors else {
            "agree": all(f["agree"] for f in got), "t_lanes": min(f["t_lanes"] for f in got),
            "t_scalar": min(f["t_scalar"] for f in got)}
    return figures


def _measure_main(selftest: str) -> None:
    # The subprocess's side of measure_candidate.
    import importlib

    module, _, name = selftest.partition(":")
    ok, t_vec, t_scalar = getattr(importlib.import_module(module), name)()
    print("SIMD-MEASURE " + json.dumps({"agree": ok, "t_lanes": t_vec, "t_scalar": t_scalar}), flush=True)


def _label(cpu_name: str, width: int) -> str:
    if cpu_name == "host":
        with contextlib.suppress(Exception):
            cpu_name = f"host ({_host()[0]})"
    return f"{cpu_name} x{width}"


def decide(figures: dict[tuple[str, int], dict]) -> tuple[tuple[str, int] | None, str]:
    """The winning candidate (None: none agrees and is faster) and the one-line reason.

    Candidates are ranked by the lanes' CPU time; each one's figure in the reason is its
    lanes / single-episode kernel ratio (both built for that candidate) and the lanes' time.
    """
    good = {c: f for c, f in figures.items()
            if "error" not in f and f["agree"] and f["t_lanes"] < f["t_scalar"]}

    def speed(c: tuple[str, int]) -> float:
        return 1.0 / good[c]["t_lanes"]

    def fig(c: tuple[str, int]) -> str:
        f = figures[c]
        if "error" in f:
            return f"{_label(*c)} failed ({f['error']})"
        if not f["agree"]:
            return f"{_label(*c)} disagrees with the scalar kernel"
        return f"{_label(*c)} {f['t_scalar'] / f['t_lanes']:.2f}x ({1e3 * f['t_lanes']:.0f} ms)"

    others = ", ".join(fig(c) for c in figures)
    if not good:
        return None, f"no candidate agrees and is faster than the scalar kernel ({others})"
    host = [c for c in good if c[0] == "host"]
    best = max(good, key=speed)
    why = "fastest agreeing candidate"
    if best[0] != "host" and host:
        best_host = max(host, key=speed)
        if speed(best) < MARGIN * speed(best_host):
            why = (f"host target kept: {_label(*best)} faster by less than {MARGIN - 1:.0%} "
                   "(a target of its own could change the single-episode kernel's last bits)")
            best = best_host
    return best, f"{why}; lanes / scalar kernel: {others}"


def ensure_measured(current_width: int, selftest: str) -> str | None:
    """Measure the candidates once for this CPU if nothing is cached; return the line said.

    Returns None when nothing was measured (cached already, fixed by the environment, or
    ``SOAPRL_SIMD_TUNE=0``). Concurrent processes wait on a lock and read the first one's
    result instead of measuring again.
    """
    if os.environ.get("SOAPRL_SIMD_TUNE", "").strip() == "0":
        return None
    if any(_set_by_user(name) for name in _FIXED):
        return None
    if cached_choice() is not None:
        return None
    path = cache_path()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path.with_suffix(".lock"), "w")  # noqa: SIM115 (closed by the with below)
    except OSError as exc:  # a read-only home: keep the defaults, say so once
        print(f"soaprl: SIMD target not measured: cannot write {path}: {exc.strerror}", file=sys.stderr)
        return None
    with lock:
        with contextlib.suppress(ImportError, OSError):
            import fcntl

            fcntl.flock(lock, fcntl.LOCK_EX)
        if cached_choice() is not None:
            return None
        figures = _measure_all(candidates(), selftest)
        best, reason = decide(figures)
        cpu_name, width = best if best is not None else ("host", current_width)
        head = (f"SIMD target {_label(cpu_name, width)}" if best is not None
                else "SIMD: lanes not faster on any target")
        line = f"{head}: {reason}"
        data = _read() or {"format": "soaprl-simd-target/1", "choices": {}}
        data["choices"][cpu_key()] = {
            "cpu_name": cpu_name, "width": width, "vectorized": best is not None, "line": line,
            "figures": {_label(*c): f for c, f in figures.items()},
        }
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1))
        os.replace(tmp, path)
    applies = "" if (cpu_name, width) == ("host", current_width) else " (applies from the next process on)"
    print(f"soaprl: {line}{applies}", file=sys.stderr, flush=True)
    return line


def describe() -> str:
    """One line: this process's target and width and, if measured, the cached choice's reason."""
    fixed = [f"{name}={os.environ[name]}" for name in _FIXED if _set_by_user(name)]
    if fixed:
        return f"SIMD target set by the environment ({', '.join(fixed)})"
    try:
        entry = cached_choice()
    except Exception as exc:  # noqa: BLE001
        return f"SIMD target: unknown ({type(exc).__name__}: {exc})"
    if entry is None:
        return "SIMD target: not measured on this CPU yet (measured on the first use of the lanes)"
    return str(entry["line"])
