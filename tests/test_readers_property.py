"""Every file reader against damaged input (hypothesis): truncation, bit flips, values of the
wrong type or out of range.

The property for each reader: it returns what was written, or raises a one-line
:class:`SoaprlError`; never another exception, and the file it read is byte-identical
afterwards. For session files, a read that succeeds must give back the original data: a
flipped byte is reported, never read as data.

Example counts are kept small so the whole module runs in seconds (see EXAMPLES).
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from soaprl.errors import SoaprlError
from soaprl.experiments.config import builtin_config_names, load_config
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.store.results import ResultsStore, summarize_results
from soaprl.store.sessions import SessionWriter, read_meta, read_session, verify_session
from soaprl.task import get_task
from soaprl.trajectory import Episode

#: Examples per property (reported in the closing note of issue 12).
EXAMPLES = {"flip": 120, "truncate": 40, "value": 80}
SETTINGS = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                      HealthCheck.too_slow])
EXAMPLES_ROOT = Path(__file__).resolve().parents[1] / "examples"


def _session_file(path: Path) -> None:
    rng = np.random.default_rng(0)
    task = get_task("cartpole")
    meta = {"task": "cartpole", "task_hash": None, "task_file": None, "seed": 0, "teacher": "noisy",
            "soap_alpha": 1.0, "w_init": [0.0] * task.reward_features().n_features,
            "config": {"task": "cartpole", "teacher": "noisy", "seed": 0, "env_options": {},
                       "max_episodes": 5},
            "state_size": 4, "action_dim": 1}
    writer = SessionWriter.create(path, meta)
    for i in range(3):
        n = 12 + 5 * i
        writer.append(Episode(index=i, states=rng.normal(size=(n, 4)) * 0.05,
                              actions=rng.uniform(-1, 1, size=(n, 1)),
                              corrections=rng.integers(-1, 2, size=(n, 1)).astype(np.int8),
                              baseline_return=float(n), terminated=True, preference=0 if i == 0 else 1,
                              extra={"k": float(i)}),
                      rng.normal(size=4), rng.normal(size=(1, 8)), rng.uniform(size=(1, 8)))
    writer.close()


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, Path]:
    """One valid file of each kind, written by soaprl itself."""
    d = tmp_path_factory.mktemp("originals")
    files = {}
    _session_file(d / "s.db")
    files["session"] = d / "s.db"
    task = get_task("cartpole")
    spec = task.reward_features()
    reward = LinearReward(spec=spec, w=np.linspace(-1, 1, spec.n_features), task="cartpole",
                          method="soap", sessions=["ab" * 32], config={"x": 1})
    files["reward"] = reward.save(d / "r.json")
    policy = LinearPolicy(task.policy_features(), action_dim=1)
    files["policy"] = policy.save(d / "p.json")
    with ResultsStore(d / "results.db") as store:
        for seed in range(3):
            store.put(f"{seed:064x}", "train", {"seed": seed}, {"steps": [1.0, 2.0, float(seed)]}, 0.1)
    files["results"] = d / "results.db"
    name = builtin_config_names("cartpole")[0]
    config = d / "config.toml"
    shutil.copy(task.configs / f"{name}.toml", config)
    files["config"] = config
    taskdir = d / "taskfile"
    shutil.copytree(EXAMPLES_ROOT / "pendulum", taskdir)
    files["taskfile"] = taskdir / "pendulum.toml"
    return files


def _damaged_copy(original: Path, data: bytes) -> Path:
    """``data`` written as a file beside copies of the original's folder mates (a task
    file needs its controller module)."""
    folder = Path(tempfile.mkdtemp(prefix="soaprl-prop-"))
    for mate in original.parent.iterdir():
        if mate.is_file() and mate != original and mate.suffix == ".py":
            shutil.copy(mate, folder / mate.name)
    path = folder / original.name
    path.write_bytes(data)
    return path


def _flip(data: bytes, position: int, bit: int) -> bytes:
    out = bytearray(data)
    out[position % len(out)] ^= 1 << bit
    return bytes(out)


def _check(read, path: Path) -> object | None:  # noqa: ANN001
    """Run a reader: a value or a one-line SoaprlError; the file is left byte-identical."""
    before = path.read_bytes()
    try:
        value = read(path)
    except SoaprlError as exc:
        assert "\n" not in str(exc), str(exc)
        value = None
    assert path.read_bytes() == before, "reading changed the file"
    # No temporary or journal file left beside it.
    assert sorted(p.name for p in path.parent.iterdir() if p.name.startswith(path.name)) == [path.name]
    shutil.rmtree(path.parent, ignore_errors=True)
    return value


def _same_session(a, b) -> bool:  # noqa: ANN001
    if len(a.episodes) != len(b.episodes) or a.config != b.config:
        return False
    for x, y in zip(a.episodes, b.episodes, strict=True):
        if not (np.array_equal(x.states, y.states) and np.array_equal(x.actions, y.actions)
                and np.array_equal(x.corrections, y.corrections) and x.preference == y.preference
                and x.baseline_return == y.baseline_return and x.extra == y.extra):
            return False
    return (all(np.array_equal(v, w) for v, w in zip(a.weights, b.weights, strict=True))
            and np.array_equal(a.policy_theta, b.policy_theta) and np.array_equal(a.psi, b.psi))


# --- sessions --------------------------------------------------------------------------------

@settings(max_examples=EXAMPLES["flip"], **SETTINGS)
@given(position=st.integers(min_value=0), bit=st.integers(0, 7))
def test_session_bit_flip_is_reported_never_read_as_data(originals, position, bit):
    original = read_session(originals["session"])
    path = _damaged_copy(originals["session"], _flip(originals["session"].read_bytes(), position, bit))
    got = _check(read_session, path)
    assert got is None or _same_session(got, original), f"byte {position} bit {bit} read as data"


@settings(max_examples=EXAMPLES["flip"] // 2, **SETTINGS)
@given(position=st.integers(min_value=0), bit=st.integers(0, 7))
def test_session_verify_and_meta_on_bit_flips(originals, position, bit):
    data = _flip(originals["session"].read_bytes(), position, bit)
    _check(verify_session, _damaged_copy(originals["session"], data))
    _check(read_meta, _damaged_copy(originals["session"], data))


@settings(max_examples=EXAMPLES["truncate"], **SETTINGS)
@given(keep=st.floats(0.0, 1.0))
def test_session_truncated(originals, keep):
    data = originals["session"].read_bytes()
    path = _damaged_copy(originals["session"], data[: int(len(data) * keep)])
    got = _check(read_session, path)
    assert got is None or _same_session(got, read_session(originals["session"]))


# --- JSON artifacts (rewards, policies) ------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=6,
)


def _paths(doc: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):  # the first few items of long arrays are enough
            out += _paths(v, (*prefix, i))
    return out


def _replace(doc: object, path: tuple, value: object) -> object:
    if not path:
        return value
    doc = json.loads(json.dumps(doc))
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


def _json_reader(kind: str):  # noqa: ANN202
    return {"reward": LinearReward.load, "policy": LinearPolicy.load}[kind]


@pytest.mark.parametrize("kind", ["reward", "policy"])
@settings(max_examples=EXAMPLES["value"], **SETTINGS)
@given(data=st.data())
def test_json_artifact_wrong_types_and_values(originals, kind, data):
    doc = json.loads(originals[kind].read_text())
    where = data.draw(st.sampled_from(_paths(doc)))
    value = data.draw(JSON_VALUES)
    text = json.dumps(_replace(doc, where, value), allow_nan=True)
    _check(_json_reader(kind), _damaged_copy(originals[kind], text.encode()))


@pytest.mark.parametrize("kind", ["reward", "policy"])
@settings(max_examples=EXAMPLES["flip"] // 2, **SETTINGS)
@given(position=st.integers(min_value=0), bit=st.integers(0, 7), keep=st.floats(0.0, 1.0))
def test_json_artifact_bit_flips_and_truncation(originals, kind, position, bit, keep):
    data = originals[kind].read_bytes()
    _check(_json_reader(kind), _damaged_copy(originals[kind], _flip(data, position, bit)))
    _check(_json_reader(kind), _damaged_copy(originals[kind], data[: int(len(data) * keep)]))


# --- the results store -----------------------------------------------------------------------

def _read_results(path: Path) -> dict:
    return summarize_results(path, verify=True)


@settings(max_examples=EXAMPLES["flip"] // 2, **SETTINGS)
@given(position=st.integers(min_value=0), bit=st.integers(0, 7), keep=st.floats(0.0, 1.0))
def test_results_store_bit_flips_and_truncation(originals, position, bit, keep):
    data = originals["results"].read_bytes()
    got = _check(_read_results, _damaged_copy(originals["results"], _flip(data, position, bit)))
    assert got is None or got["jobs"] == 3
    _check(_read_results, _damaged_copy(originals["results"], data[: int(len(data) * keep)]))


@settings(max_examples=EXAMPLES["flip"] // 3, **SETTINGS)
@given(position=st.integers(min_value=0), bit=st.integers(0, 7))
def test_results_store_rows_on_bit_flips(originals, position, bit):
    # The store a train run opens (it may write: WAL, claims); only the one-line error is checked.
    path = _damaged_copy(originals["results"], _flip(originals["results"].read_bytes(), position, bit))
    try:
        with ResultsStore(path, create=False) as store:
            for key in sorted(store.done_keys()):
                got = store.get(key)
                assert got is None or got["steps"][:2] == [1.0, 2.0]
    except SoaprlError as exc:
        assert "\n" not in str(exc)
    finally:
        shutil.rmtree(path.parent, ignore_errors=True)


# --- TOML: experiment configs and task files -------------------------------------------------

TOML_VALUES = st.sampled_from([
    '"many"', "-1", "0", "1e400", "-1e400", "nan", "inf", "1.5", "true", "[]", '[1, "a"]',
    "[[1, 2], [3]]", "{}", '{ a = 1 }', '""', "99999999999999999999", "[-1.0, 1e308]",
    '"Pendulum-v9"', '"nope:nothing"',
])
_ASSIGNMENT = re.compile(r"^(\s*[A-Za-z_][A-Za-z0-9_]*\s*=\s*)(.+)$")


def _replace_value(text: str, line_no: int, value: str) -> str:
    lines = text.splitlines()
    candidates = [i for i, ln in enumerate(lines) if _ASSIGNMENT.match(ln)]
    i = candidates[line_no % len(candidates)]
    lines[i] = _ASSIGNMENT.sub(lambda m: m.group(1) + value, lines[i])
    return "\n".join(lines) + "\n"


def _load_task_file(path: Path) -> object:
    from soaprl.taskfile import load_task_file

    return load_task_file(path)


TOML_READERS = {"config": load_config, "taskfile": _load_task_file}


@pytest.mark.parametrize("kind", ["config", "taskfile"])
@settings(max_examples=EXAMPLES["value"], **SETTINGS)
@given(line_no=st.integers(min_value=0), value=TOML_VALUES)
def test_toml_wrong_types_and_values(originals, kind, line_no, value):
    text = _replace_value(originals[kind].read_text(), line_no, value)
    _check(TOML_READERS[kind], _damaged_copy(originals[kind], text.encode()))


@pytest.mark.parametrize("kind", ["config", "taskfile"])
@settings(max_examples=EXAMPLES["flip"] // 3, **SETTINGS)
@given(position=st.integers(min_value=0), bit=st.integers(0, 7), keep=st.floats(0.0, 1.0))
def test_toml_bit_flips_and_truncation(originals, kind, position, bit, keep):
    data = originals[kind].read_bytes()
    _check(TOML_READERS[kind], _damaged_copy(originals[kind], _flip(data, position, bit)))
    _check(TOML_READERS[kind], _damaged_copy(originals[kind], data[: int(len(data) * keep)]))


# --- verification cannot be switched off from inside the file ---------------------------------

CLAIMS = st.sampled_from(["1", "0", "-1", "1.0", '"1"', "null"])
EDITS = st.sampled_from(["step", "episode", "w"])


def _claim_older_schema(path: Path, claim: str, edit: str, drop_meta_checksum: bool) -> None:
    import sqlite3

    from soaprl.store.sessions import META_CHECKSUM

    conn = sqlite3.connect(path)
    try:
        conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (claim,))
        if drop_meta_checksum:
            conn.execute("DELETE FROM meta WHERE key = ?", (META_CHECKSUM,))
        if edit == "step":
            conn.execute("UPDATE steps SET state = '[0.5, 0.5, 0.5, 0.5]' WHERE episode = 1 AND t = 3")
        elif edit == "episode":
            conn.execute("UPDATE episodes SET preference = -preference WHERE idx = 2")
        else:
            conn.execute("UPDATE episodes SET w = '[9.0, 9.0, 9.0, 9.0]' WHERE idx = 1")
        conn.commit()
    finally:
        conn.close()


@settings(max_examples=24, **SETTINGS)
@given(claim=CLAIMS, edit=EDITS, drop=st.booleans())
def test_a_claimed_older_schema_does_not_switch_verification_off(originals, claim, edit, drop):
    # The file holds schema 2's checksums: whatever its metadata says, an edit is found.
    path = _damaged_copy(originals["session"], originals["session"].read_bytes())
    _claim_older_schema(path, claim, edit, drop)
    with pytest.raises(SoaprlError):
        verify_session(path)
    with pytest.raises(SoaprlError):
        read_session(path)
    shutil.rmtree(path.parent, ignore_errors=True)
