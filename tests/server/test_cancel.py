"""A connection taken over while its session file is being written or closed waits for it."""

from __future__ import annotations

import asyncio
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from soaprl.server.live import to_the_end


@pytest.mark.timeout(60)
@pytest.mark.parametrize("cancels", [1, 2, 5])
def test_work_ends_before_a_cancelled_task_leaves_however_often_cancelled(cancels):
    started, release, ended = threading.Event(), threading.Event(), threading.Event()

    def work() -> str:
        started.set()
        release.wait(30)
        ended.set()
        return "closed"

    async def main() -> tuple[bool, bool]:
        with ThreadPoolExecutor(1) as pool:
            lock = asyncio.Lock()

            async def holder() -> None:
                async with lock:  # as the participant's lock in the server
                    await to_the_end(asyncio.get_running_loop().run_in_executor(pool, work))

            task = asyncio.create_task(holder())
            while not started.is_set():
                await asyncio.sleep(0.001)
            for _ in range(cancels):  # a disconnect's close, then takeovers arriving meanwhile
                task.cancel()
                await asyncio.sleep(0.01)
            free_early = not task.done() and not lock.locked()
            release.set()
            with pytest.raises(asyncio.CancelledError):
                await task
            return free_early, ended.is_set()

    free_early, ended_first = asyncio.run(main())
    assert not free_early, "the lock was released while the session was still being closed"
    assert ended_first


def test_the_result_comes_back_when_not_cancelled():
    async def main() -> int:
        with ThreadPoolExecutor(1) as pool:
            return await to_the_end(asyncio.get_running_loop().run_in_executor(pool, lambda: 7))

    assert asyncio.run(main()) == 7
