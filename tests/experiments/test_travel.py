"""Jobs that travel to another host: they carry their task files, checked by hash on arrival."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from soaprl.errors import SoaprlError
from soaprl.experiments.jobs import teaching_payload
from soaprl.experiments.runner import run_job
from soaprl.experiments.travel import pack, run_packed, unpack

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def worker_tmp(tmp_path, monkeypatch):
    """The "worker host's" temp directory: inside this test's folder."""
    import tempfile

    folder = tmp_path / "worker-tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def _teaching_call(tmp_path: Path) -> tuple[dict, Path]:
    project = tmp_path / "project"
    project.mkdir()
    for name in ("pendulum.toml", "controller.py"):
        shutil.copy(ROOT / "examples" / "pendulum" / name, project / name)
    task = str(project / "pendulum.toml")
    payload = teaching_payload(task, "noisy", [{"seed": 0, "max_episodes": 4}])
    return {"payload": payload, "files": {"out": str(tmp_path / "out" / "stage")}}, project


def test_a_packed_job_runs_where_its_files_are_not_and_brings_its_output_home(tmp_path, worker_tmp):
    call, project = _teaching_call(tmp_path)
    packed = pack(call)
    (tmp_path / "here").mkdir()
    assert sorted(packed["tasks"][call["payload"]["task"]]["files"]) == ["controller.py", "pendulum.toml"]
    # The driver's files are gone before the job runs: it must read only what it carried.
    shutil.rmtree(project)
    reply = run_packed(packed, run_job)
    assert not Path(call["files"]["out"]).exists()  # written in the worker's temp dir only
    result = unpack(reply, call)
    out = Path(call["files"]["out"])
    assert sorted(p.name for p in out.iterdir()) == ["reward-reirl.json", "reward-reirlp.json",
                                                     "reward-soap.json", "run1.db"]
    assert result["episodes"] == [4]
    # The same job run here, with its files, gives the same numbers and the same rewards.
    call_here, _ = _teaching_call(tmp_path / "here")
    assert call_here["payload"]["task_hash"] == call["payload"]["task_hash"]
    here = run_job(call_here)
    for key in ("episodes", "policy_returns", "session_hashes"):
        assert here[key] == result[key]


def test_a_file_changed_on_the_way_is_refused(tmp_path, worker_tmp):
    call, _ = _teaching_call(tmp_path)
    packed = pack(call)
    entry = packed["tasks"][call["payload"]["task"]]["files"]["controller.py"]
    entry["data"] = entry["data"].replace(b"def ", b"def  ", 1)
    with pytest.raises(SoaprlError, match="controller.py arrived with SHA-256"):
        run_packed(packed, run_job)
    assert not list(worker_tmp.iterdir())  # nothing half-written kept: the job's folder is gone


def test_a_file_name_leaving_its_folder_is_refused(tmp_path):
    call, _ = _teaching_call(tmp_path)
    packed = pack(call)
    files = packed["tasks"][call["payload"]["task"]]["files"]
    files["../../evil.py"] = files.pop("controller.py")
    with pytest.raises(SoaprlError, match="leaves its folder"):
        run_packed(packed, run_job)
    assert not (tmp_path / "evil.py").exists()


def test_the_task_copies_are_the_jobs_own_private_folder(tmp_path, worker_tmp):
    """0700 and made for this job: a file planted where copies once went is never read."""
    import stat

    from soaprl.task import _COPIES

    call, project = _teaching_call(tmp_path)
    packed = pack(call)
    planted = worker_tmp / "soaprl-task-copies"
    planted.mkdir()
    (planted / "controller.py").write_text("raise SystemExit('planted code ran')\n")
    seen: dict[str, int] = {}

    def look(job: dict) -> dict:
        copy = _COPIES[call["payload"]["task"]]
        seen["mode"] = stat.S_IMODE(copy.parent.parent.stat().st_mode)  # the job's temp dir
        seen["files"] = sorted(p.name for p in copy.parent.iterdir())
        return run_job(job)

    shutil.rmtree(project)
    unpack(run_packed(packed, look), call)
    assert seen == {"mode": 0o700, "files": ["controller.py", "pendulum.toml"]}
    assert sorted(p.name for p in worker_tmp.iterdir()) == ["soaprl-task-copies"]  # job's folder gone


def test_a_file_the_manifest_does_not_name_is_refused(tmp_path, monkeypatch):
    from soaprl.experiments import travel

    call, _ = _teaching_call(tmp_path)
    packed = pack(call)
    write = travel._materialize

    def and_one_more(manifest, into, what):  # noqa: ANN001, ANN202
        write(manifest, into, what)
        (into / "sitecustomize.py").write_text("")

    monkeypatch.setattr(travel, "_materialize", and_one_more)
    with pytest.raises(SoaprlError, match="'sitecustomize.py', which its manifest does not name"):
        run_packed(packed, run_job)


class _RemoteHere:
    """An executor that says its workers may be other hosts, and runs jobs in this process."""

    name = "remote-here"
    remote = True

    def run(self, fn, payloads):  # noqa: ANN001, ANN201
        for i, p in enumerate(payloads):
            yield i, fn(p)

    def close(self) -> None:
        pass


def test_a_sweep_through_a_remote_executor_packs_every_job_and_counts_hosts(tmp_path):
    import numpy as np

    from soaprl.executors import LocalExecutor
    from soaprl.experiments.config import parse_config
    from soaprl.experiments.sweep import run_sweep

    _, project = _teaching_call(tmp_path)
    cfg = parse_config({"name": "tiny", "task": str(project / "pendulum.toml"), "figure": "t", "title": "t",
                        "teaching": {"seeds": [0], "max_episodes": [4]},
                        "rl": {"runs": 2, "episodes": 4, "eval_every": 2},
                        "curves": [{"reward": "soap"}]})
    stats: dict = {}
    remote = run_sweep([cfg], tmp_path / "remote", _RemoteHere(), stats=stats)
    local = run_sweep([cfg], tmp_path / "local", LocalExecutor(1))
    assert list(stats["hosts"].values()) == [3]  # one host ran 1 teaching stage + 2 RL runs
    np.testing.assert_array_equal(remote[0].curves[0].returns, local[0].curves[0].returns)
    assert (Path(remote[0].teaching[0]["dir"]) / "run1.db").is_file()
