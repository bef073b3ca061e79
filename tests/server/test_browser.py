"""Participants in real headless Chromium (Debian's chromium + chromium-driver, Selenium 4).

A participant consents, teaches the cart-pole with held arrow keys (the connection dropped
once), answers the prompts, then fills the questionnaire by keyboard only: a sentence with
every study key in the free-text answer and every slider set with the arrow, Home and End
keys; the exported answers read back equal. A hostile study file (script in every string)
runs nothing and shows its texts literally. With SOAPRL_SCREENSHOTS=1 every stage is saved
into docs/images/ at 1000 px and at a phone's width (390 px).
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
import os
import shutil
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from soaprl.server.client import SimulatedParticipant
from soaprl.store.sessions import read_session, verify_session
from tests.server.conftest import ADMIN, ROOT

CHROMIUM, DRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
if not (Path(CHROMIUM).exists() and Path(DRIVER).exists()):
    pytest.skip(f"needs Debian's chromium and chromium-driver ({CHROMIUM}, {DRIVER}); "
                "install them with scripts/ci_services.sh", allow_module_level=True)
webdriver = pytest.importorskip("selenium.webdriver", reason="needs selenium (the 'server' extra)")

SHOTS = os.environ.get("SOAPRL_SCREENSHOTS") == "1"
IMAGES = ROOT / "docs" / "images"
WIDE, PHONE = (1000, 760), (390, 844)


def _chromium(size):
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="soaprl-chromium-")
    options = Options()
    options.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync",
                 f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    driver.set_page_load_timeout(60)
    return driver, profile


@pytest.fixture
def browser():
    drivers = []

    def make(size=WIDE):
        driver, profile = _chromium(size)
        drivers.append((driver, profile))
        return driver

    yield make
    for driver, profile in drivers:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _body(driver):
    from selenium.webdriver.common.by import By

    return driver.find_element(By.TAG_NAME, "body").text


def _wait(driver, css, timeout=30.0):
    from selenium.webdriver.common.by import By

    deadline = time.time() + timeout
    while time.time() < deadline:
        found = driver.find_elements(By.CSS_SELECTOR, css)
        if found and found[0].is_displayed():
            return found[0]
        time.sleep(0.02)
    raise AssertionError(f"{css} did not show up; page: {_body(driver)}")


def _wait_text(driver, css, text, timeout=30.0):
    from selenium.webdriver.common.by import By

    deadline = time.time() + timeout
    while time.time() < deadline:
        found = driver.find_elements(By.CSS_SELECTOR, css)
        if found and text in found[0].text:
            return found[0]
        time.sleep(0.02)
    raise AssertionError(f"{text!r} did not show in {css}; page: {_body(driver)}")


def _shot(driver, name, width=None):
    """Save the page as docs/images/study-NAME-{wide,phone}.png (``width``: emulate that one)."""
    if not SHOTS:
        return
    if width is not None:
        driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
            "width": width, "height": PHONE[1], "deviceScaleFactor": 1, "mobile": False})
    width = driver.execute_script("return window.innerWidth")
    suffix = "phone" if width < 600 else "wide"
    # The whole page, not just the window: the screenshot shows the stage from top to bottom.
    height = driver.execute_script("return document.documentElement.scrollHeight")
    view = driver.execute_script("return window.innerHeight")
    if height <= view:  # fits: at once (a live frame does not wait for a relayout)
        driver.save_screenshot(str(IMAGES / f"study-{name}-{suffix}.png"))
        driver.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})
        return
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
        "width": width, "height": max(view, height), "deviceScaleFactor": 1, "mobile": False})
    try:
        driver.save_screenshot(str(IMAGES / f"study-{name}-{suffix}.png"))
    finally:
        driver.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})


def _wait_corrections(driver, timeout=30.0):
    """Wait until the page counts a correction in this episode; the count."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        text = driver.find_element("id", "correction-count").text
        if text and int(text.rsplit(" ", 1)[1]) > 0:
            return int(text.rsplit(" ", 1)[1])
        time.sleep(0.02)
    raise AssertionError(f"no correction counted; page: {_body(driver)}")


def _hold_and_shoot(driver, key, name):
    """Hold ``key`` in the episode that just started; with SOAPRL_SCREENSHOTS=1 also save the
    teaching stage with the key held, paused for the picture (a full-page screenshot takes
    longer than the pole takes to fall), then resume."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    if not SHOTS:
        ActionChains(driver).key_down(key).perform()
        return
    try:
        _wait_phase(driver, "step")
        _keys(driver, Keys.SPACE)
        _wait_text(driver, "#overlay", "Paused", timeout=5)
        ActionChains(driver).key_down(key).perform()
        _keys(driver, Keys.SPACE)
        _wait_corrections(driver, timeout=5)
        _keys(driver, Keys.SPACE)
        _wait_text(driver, "#overlay", "Paused", timeout=5)
    except AssertionError:
        return  # the episode ended first (a loaded machine): no picture this time
    _shot(driver, name)
    _keys(driver, Keys.SPACE)


def _wait_phase(driver, phase, timeout=30.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if driver.execute_script("return window.soaprlPage.phase()") == phase:
            return
        time.sleep(0.005)
    raise AssertionError(f"the page never reached {phase}; page: {_body(driver)}")


def _pixel(driver, x, y):
    return driver.execute_script(
        "const c = document.getElementById('screen');"
        "return Array.from(c.getContext('2d').getImageData(arguments[0], arguments[1], 1, 1).data);",
        x, y)


def _active(driver):
    return driver.execute_script("return document.activeElement.id")


def _keys(driver, *keys):
    from selenium.webdriver.common.action_chains import ActionChains

    chain = ActionChains(driver)
    for k in keys:
        chain.send_keys(k)
    chain.perform()


def _auth():
    return {"authorization": f"Bearer {ADMIN}"}


def _answers(server):
    req = urllib.request.Request(server.url + "/admin/download/answers.csv", headers=_auth())
    return list(csv.DictReader(io.StringIO(urllib.request.urlopen(req).read().decode())))


def _no_horizontal_scroll(driver):
    """Neither the page nor a scrolling box in it (the dashboard's table) scrolls sideways."""
    return driver.execute_script(
        "const boxes = [document.documentElement, ...document.querySelectorAll('.table-wrap')];"
        "return boxes.every((b) => b.scrollWidth <= b.clientWidth);")


SENTENCE = "before the fall, when concerned I braked:\nc n w b f, Space and Enter"
#: Slider -> the keys that set it (from its untouched middle) and the value they give.
SLIDERS = [("Home", 1), ("End", 21), ("Home Right Right Right", 4), ("Right", 12),
           ("Left Left", 9), ("End Left", 20)]


def _set_slider(driver, spec):
    from selenium.webdriver.common.keys import Keys

    names = {"Home": Keys.HOME, "End": Keys.END, "Right": Keys.ARROW_RIGHT, "Left": Keys.ARROW_LEFT}
    _keys(driver, *(names[k] for k in spec.split()))


def test_a_participant_teaches_and_answers_by_keyboard_in_headless_chromium(server_factory, browser):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    import soaprl

    # Screenshots at quarter speed: the pole stays up long enough to be photographed.
    server = server_factory(participants=2, episodes=3, speed=0.25 if SHOTS else 1.0)
    driver = browser()
    driver.get(f"{server.url}/p/{server.tokens()[0]}")
    _wait(driver, "#agree")
    _shot(driver, "consent")
    assert _no_horizontal_scroll(driver)
    driver.find_element("id", "agree").click()
    _wait(driver, "#begin")
    legend = _body(driver)
    for label in ("←", "→", "Space", "Enter", "B", "W", "N", "F"):
        assert label in legend
    _shot(driver, "instructions")
    _wait(driver, "#begin").click()
    for episode in range(3):
        start = _wait(driver, "#start-episode")
        assert start.text.startswith(f"Start episode {episode + 1}")
        _wait_text(driver, "#episode-count", f"Episode {episode + 1} of up to 3")
        if episode == 0:
            # The task is drawn before the first start: the pole stands above the cart.
            assert _pixel(driver, 300, 230)[:3] == [0xca, 0x6a, 0x24]
            _shot(driver, "ready")
        if episode == 1:
            # The connection drops mid-episode: the page reconnects, and the participant
            # continues after the last committed episode (episode 2 again).
            # Paused at once, so the drop comes before the pole can fall.
            start.click()
            _wait_phase(driver, "step")
            _keys(driver, Keys.SPACE)
            _wait_text(driver, "#overlay", "Paused")
            driver.execute_script("window.soaprlPage.drop()")
            _wait_text(driver, "#overlay", "Connection lost")
            assert _wait(driver, "#start-episode").text.startswith("Start episode 2")
        if episode == 2:
            _keys(driver, Keys.ENTER)  # Enter starts the episode, as the button says
        else:
            _wait(driver, "#start-episode").click()
        # Hold right, then left, while the episode runs (real keydown/keyup events).
        if episode == 2:
            _hold_and_shoot(driver, Keys.ARROW_RIGHT, "teaching")
        else:
            ActionChains(driver).key_down(Keys.ARROW_RIGHT).perform()
        _wait_corrections(driver)
        keys = ActionChains(driver)
        keys.pause(0.25).key_up(Keys.ARROW_RIGHT).pause(0.1)
        keys.key_down(Keys.ARROW_LEFT).perform()
        # Left is still held when the episode ends: the arrows are not lit under the prompt.
        _wait(driver, "#worse" if episode == 2 else ("#better" if episode == 1 else "#continue"),
              timeout=60)
        assert _pixel(driver, 600 - 10 - 9, 200)[:3] != [0xff, 0xc4, 0x00]
        assert _pixel(driver, 10 + 9, 200)[:3] == [0xbb, 0xbb, 0xbb]
        ActionChains(driver).key_up(Keys.ARROW_LEFT).perform()
        count = int(driver.find_element("id", "correction-count").text.rsplit(" ", 1)[1])
        assert count > 0
        if episode > 0:
            _shot(driver, "preference") if episode == 1 else None
            _keys(driver, "b" if episode == 1 else "w")  # the keys answer the prompts
        if episode < 2:
            _wait(driver, "#continue")
            if episode == 0:
                assert "Episode 1" in _body(driver)
                _shot(driver, "green-light")
            _wait(driver, "#continue").click()
    # The questionnaire, by keyboard only, after teaching in the same page load.
    _wait(driver, "#q-0")
    assert _active(driver) == "q-h"
    assert "Very low" in _body(driver) and "Perfect" in _body(driver) and "Failure" in _body(driver)
    _shot(driver, "questionnaire")
    for i, (spec, _value) in enumerate(SLIDERS[:5]):
        _keys(driver, Keys.TAB)
        assert _active(driver) == f"q-{i}"
        _set_slider(driver, spec)
    _keys(driver, Keys.TAB, Keys.TAB)  # past the last slider, untouched, into the text box
    assert _active(driver) == "q-6"
    _keys(driver, *SENTENCE.replace("\n", Keys.ENTER))
    _keys(driver, Keys.TAB)
    assert _active(driver) == "submit"
    _keys(driver, Keys.ENTER)
    # No default position: the untouched slider is named and focused, nothing is saved.
    _wait_text(driver, "#missing", "Frustration")
    assert _active(driver) == "q-5" and _answers(server) == []
    _shot(driver, "questionnaire-missing")
    _shot(driver, "questionnaire-missing", width=PHONE[0])
    _set_slider(driver, SLIDERS[5][0])
    _keys(driver, Keys.TAB, Keys.TAB, Keys.ENTER)
    assert _wait(driver, "#code").text == "SOAP-4711"
    _shot(driver, "done")
    got = {r["item"]: r["answer"] for r in _answers(server)}
    ids = ["tlx_mental", "tlx_physical", "tlx_temporal", "tlx_performance", "tlx_effort",
           "tlx_frustration"]
    assert got == {**{q: str(v) for q, (_s, v) in zip(ids, SLIDERS, strict=True)},
                   "comments": SENTENCE}
    # The dashboard: cookie after the first visit, finished column, no sideways scroll at 1000 px.
    driver.get(f"{server.url}/admin?token={ADMIN}")
    _wait_text(driver, "#table tbody", "finished")
    assert driver.current_url.endswith("/admin")  # the token left the address bar
    assert _no_horizontal_scroll(driver)
    # The table says what the progress API says: stage, and the below-pace episodes (1-based).
    rows = json.loads(urllib.request.urlopen(urllib.request.Request(
        server.url + "/admin/api/progress", headers=_auth())).read())["participants"]
    want = [(", ".join(str(i + 1) for i in r["progress"].get(t, {}).get("below_pace", [])),
             "finished" if r["finished"] else "") for r in rows for t in r["tasks"]]
    shown = driver.execute_script(
        "return [...document.querySelectorAll('#table tbody tr')]"
        ".map((r) => [r.cells[9].textContent, r.cells[10].textContent]);")
    assert [(pace.removeprefix("episodes "), stage) for pace, stage in shown] == want
    assert want[0][1] == "finished" and want[1][1] == ""
    _shot(driver, "dashboard")
    _shot(driver, "dashboard", width=PHONE[0])
    session = sorted((server.root / "sessions").glob("*.db"))[0]
    verify_session(session)
    s = read_session(session)
    assert len(s.episodes) == 3 and s.episodes[-1].green_light
    assert [e.preference for e in s.episodes] == [0, 1, -1]
    assert [e.index for e in s.episodes] == [0, 1, 2]  # the dropped episode 2 is not kept
    assert sum(e.n_corrections for e in s.episodes) > 0
    reward = soaprl.learn_reward(session)
    assert reward.w.shape[0] > 0
    result = soaprl.train("cartpole", reward=reward, episodes=3, eval_every=3, init_policy=session)
    assert len(result.runs) == 1


def test_the_stages_fit_a_phone_and_a_declined_consent_ends_the_study(server_factory, browser):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    server = server_factory(participants=2, episodes=2, speed=0.25 if SHOTS else 1.0)
    a, b = server.tokens()
    driver = browser(PHONE)
    driver.get(f"{server.url}/p/{a}")
    _wait(driver, "#decline")
    assert _no_horizontal_scroll(driver)
    _shot(driver, "consent")
    _wait(driver, "#decline").click()
    _wait_text(driver, "#stage-declined", "You chose not to take part")
    _shot(driver, "declined")
    if SHOTS:  # the same stage at 1000 px
        driver.set_window_size(*WIDE)
        _shot(driver, "declined")
        driver.set_window_size(*PHONE)
    driver.get(f"{server.url}/p/{a}")  # a reload: still declined, no way to teach
    _wait(driver, "#stage-declined")
    assert not driver.find_element("id", "begin").is_displayed()
    driver.get(f"{server.url}/p/{b}")
    _wait(driver, "#agree").click()
    _wait(driver, "#begin")
    assert _no_horizontal_scroll(driver)
    _shot(driver, "instructions")
    _wait(driver, "#begin").click()
    for episode in range(2):
        _wait(driver, "#start-episode")
        if episode == 0:
            assert _no_horizontal_scroll(driver)
            _shot(driver, "ready")
        _wait(driver, "#start-episode").click()
        if episode == 1:
            _hold_and_shoot(driver, Keys.ARROW_LEFT, "teaching")
        else:
            ActionChains(driver).key_down(Keys.ARROW_LEFT).perform()
        _wait_corrections(driver)
        ActionChains(driver).pause(0.2).key_up(Keys.ARROW_LEFT).perform()
        if episode == 0:
            _wait(driver, "#continue")
            _shot(driver, "green-light")
            _wait(driver, "#continue").click()
        else:
            _wait(driver, "#cant_tell")
            _shot(driver, "preference")
            _wait(driver, "#cant_tell").click()
    _wait(driver, "#q-0")
    assert _no_horizontal_scroll(driver)
    _shot(driver, "questionnaire")
    for i in range(6):
        driver.find_element("id", f"q-{i}").send_keys(Keys.END)
    driver.find_element("id", "q-6").send_keys("phone")
    driver.find_element("id", "submit").click()
    _wait(driver, "#code")
    assert _no_horizontal_scroll(driver)
    _shot(driver, "done")
    rows = json.loads(urllib.request.urlopen(urllib.request.Request(
        server.url + "/admin/api/progress", headers=_auth())).read())["participants"]
    assert [(r["declined"], bool(r["finished"])) for r in rows] == [(True, False), (False, True)]


PAYLOAD = "<img src=x onerror=\"window.__pwned=1;document.title='pwned'\"><script>window.__pwned=2</script>"
HOSTILE = """
[study]
name = "hostile"
title = {p}
participants = 1
instructions = {p}
consent = {p}
completion_code = {p}
nasa_tlx = false

[[task]]
name = "cartpole"
episodes = 1

[[condition]]
name = {p}
speed = 4.0

[[question]]
id = {p}
text = {p}
kind = "scale"

[[question]]
id = {q}
text = {q}
kind = "text"
"""


def test_a_hostile_study_file_runs_nothing_and_shows_its_texts_literally(server_factory, browser,
                                                                        tmp_path):
    from selenium.webdriver.common.keys import Keys

    path = tmp_path / "hostile.toml"
    path.write_text(HOSTILE.format(p=json.dumps(PAYLOAD), q=json.dumps(PAYLOAD + " 2")))
    server = server_factory(study=path)
    token = server.tokens()[0]
    driver = browser()

    def clean():
        assert driver.execute_script("return window.__pwned === undefined")
        assert driver.title != "pwned"

    driver.get(f"{server.url}/p/{token}")
    _wait(driver, "#agree")
    clean()
    assert driver.find_element("id", "title").text == PAYLOAD
    assert driver.title == PAYLOAD
    assert driver.find_element("id", "consent-text").text == PAYLOAD
    assert not driver.find_elements("css selector", "main img, main script")
    driver.find_element("id", "agree").click()
    _wait(driver, "#begin")
    assert driver.find_element("id", "instructions-text").text == PAYLOAD
    clean()
    # Teach the one episode with a simulated participant; the page then shows the questionnaire.
    asyncio.run(SimulatedParticipant(server.url, token, teacher="noisy").teach())
    driver.refresh()
    _wait(driver, "#q-0")
    clean()
    assert driver.find_element("id", "ql-0").text == PAYLOAD
    assert driver.find_element("id", "ql-1").text == PAYLOAD + " 2"
    assert not driver.find_elements("css selector", "main img, main script")
    driver.find_element("id", "q-0").send_keys(Keys.HOME)
    formula = '=HYPERLINK("http://evil.example","click")'
    driver.find_element("id", "q-1").send_keys(formula)
    driver.find_element("id", "submit").click()
    assert _wait(driver, "#code").text == PAYLOAD
    clean()
    driver.get(f"{server.url}/admin?token={ADMIN}")
    _wait_text(driver, "#table tbody", "finished")
    clean()
    assert PAYLOAD in driver.find_element("css selector", "#table tbody").text  # the condition
    assert driver.find_element("id", "title").text == PAYLOAD + ": dashboard"
    # The answers come back as data: the formula behind a leading quote.
    got = {r["item"]: r["answer"] for r in _answers(server)}
    assert got == {PAYLOAD: "1", PAYLOAD + " 2": "'" + formula}


def test_two_tabs_one_live_the_other_shows_the_takeover_message(server_factory, browser):
    server = server_factory(participants=1, episodes=2, speed=1.0)
    token = server.tokens()[0]
    SimulatedParticipant(server.url, token).consent()
    driver = browser()
    link = f"{server.url}/p/{token}"
    driver.get(link)
    _wait(driver, "#begin").click()
    _wait(driver, "#start-episode")
    first = driver.current_window_handle
    driver.switch_to.new_window("tab")  # a second real tab of the same participant
    second = driver.current_window_handle
    driver.get(link)
    _wait(driver, "#begin").click()
    _wait(driver, "#start-episode")
    driver.switch_to.window(first)
    message = _wait(driver, "#takeover-h")
    assert message.text == "This study is open in another tab or window."
    _shot(driver, "takeover")
    _shot(driver, "takeover", width=PHONE[0])
    # No automatic reconnect: the first tab stays out, the second keeps its live connection.
    deadline = time.time() + 3
    while time.time() < deadline:
        assert driver.find_element("id", "stage-takeover").is_displayed()
        time.sleep(0.1)
    driver.switch_to.window(second)
    assert driver.find_element("id", "start-episode").is_displayed()
    assert not driver.find_element("id", "stage-takeover").is_displayed()
    # The first tab takes it back and teaches to the questionnaire; the second is told.
    driver.switch_to.window(first)
    _wait(driver, "#take-back").click()
    for episode in range(2):
        _wait(driver, "#start-episode").click()
        if episode == 0:
            _wait(driver, "#continue", timeout=60).click()
        else:
            _wait(driver, "#better", timeout=60).click()
    _wait(driver, "#q-0")
    driver.switch_to.window(second)
    _wait(driver, "#takeover-h")
    session = sorted((server.root / "sessions").glob("*.db"))[0]
    verify_session(session)
    assert len(read_session(session).episodes) == 2
    # No lock is left: another connection of the participant is served at once.
    p = SimulatedParticipant(server.url, token)
    asyncio.run(p.teach())
    assert not p.stats.errors


def _answer_prompts(driver):
    """Answer the prompts after an episode's steps: worse, then teach another (if asked)."""
    found = _wait(driver, "#worse, #continue", timeout=60)
    if found.get_attribute("id") == "worse":
        found.click()
        found = _wait(driver, "#continue, #q-0", timeout=60)  # the budget's last: no green light
    if found.get_attribute("id") == "continue":
        found.click()


def test_the_page_shows_the_pace_notice_while_a_cpu_hog_slows_the_server(tmp_path, browser):
    import subprocess
    import sys

    from tests.server.conftest import Server, write_study

    study = write_study(tmp_path, participants=1, episodes=3, speed=4.0)  # 200 frames a second
    server = Server(study, tmp_path / "root", nice=10).start()  # the hog takes its cores
    hogs = []
    try:
        token = server.tokens()[0]
        SimulatedParticipant(server.url, token).consent()
        driver = browser()
        driver.get(f"{server.url}/p/{token}")
        _wait(driver, "#begin").click()
        # Count every time the notice is shown (an episode may end before a poll sees it).
        driver.execute_script(
            "window.__paceShown = 0; const n = document.getElementById('pace-notice');"
            "new MutationObserver(() => { if (!n.hidden) window.__paceShown += 1; })"
            ".observe(n, {attributes: true});")
        hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                for _ in range(os.cpu_count() or 2)]
        for _episode in range(3):
            _wait(driver, "#start-episode", timeout=60).click()
            _answer_prompts(driver)
            if driver.execute_script("return window.__paceShown") > 0:
                break
        for hog in hogs:
            hog.kill()
        assert driver.execute_script("return window.__paceShown") > 0
        # Hidden again once the server caught up (it says so at the latest when the steps end).
        assert not driver.find_element("id", "pace-notice").is_displayed()
        rows = json.loads(urllib.request.urlopen(urllib.request.Request(
            server.url + "/admin/api/progress", headers=_auth())).read())["participants"]
        assert rows[0]["progress"]["cartpole"]["below_pace"]
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
        server.stop()
