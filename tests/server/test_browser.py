"""A participant in real headless Chromium (Debian's chromium + chromium-driver, Selenium 4).

Opens the link, consents, teaches the cart-pole with held arrow keys, answers the preference
prompts, gives the green light, fills the questionnaire; the session verifies and
learn-reward and train run on it. Screenshots go to docs/images/ when SOAPRL_SCREENSHOTS=1.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import pytest

from soaprl.store.sessions import read_session, verify_session
from tests.server.conftest import ADMIN, ROOT

CHROMIUM, DRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
if not (Path(CHROMIUM).exists() and Path(DRIVER).exists()):
    pytest.skip(f"needs Debian's chromium and chromium-driver ({CHROMIUM}, {DRIVER}); "
                "install them with scripts/ci_services.sh", allow_module_level=True)
webdriver = pytest.importorskip("selenium.webdriver", reason="needs selenium (the 'server' extra)")


@pytest.fixture
def browser():
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="soaprl-chromium-")
    options = Options()
    options.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync",
                 f"--user-data-dir={profile}", "--window-size=1180,760"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


def _wait(driver, css, timeout=30.0):
    from selenium.webdriver.common.by import By

    deadline = time.time() + timeout
    while time.time() < deadline:
        found = driver.find_elements(By.CSS_SELECTOR, css)
        if found and found[0].is_displayed():
            return found[0]
        time.sleep(0.02)
    raise AssertionError(f"{css} did not show up; page: {driver.find_element(By.TAG_NAME, 'body').text}")


def _wait_text(driver, css, text, timeout=30.0):
    from selenium.webdriver.common.by import By

    deadline = time.time() + timeout
    while time.time() < deadline:
        found = driver.find_elements(By.CSS_SELECTOR, css)
        if found and text in found[0].text:
            return
        time.sleep(0.02)
    raise AssertionError(f"{text!r} did not show in {css}")


def test_a_participant_teaches_the_cartpole_in_headless_chromium(server_factory, browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    import soaprl

    server = server_factory(participants=1, episodes=3, speed=1.0)
    shots = os.environ.get("SOAPRL_SCREENSHOTS") == "1"
    browser.get(f"{server.url}/p/{server.tokens()[0]}")
    _wait(browser, "#agree").click()
    _wait(browser, "#begin").click()
    for episode in range(3):
        if episode == 1:
            # The connection drops mid-episode: the screen clears, the page reconnects, and
            # the participant continues after the last committed episode (episode 1 again).
            _wait(browser, "#start-episode").click()
            _wait_text(browser, "#bar", "episode 1")
            browser.execute_script("ws.close()")
            _wait_text(browser, "#overlay", "Connection lost")
            assert _wait(browser, "#start-episode").text.startswith("Start episode 1")
        _wait(browser, "#start-episode").click()
        # Hold right, then left, while the episode runs (real keydown/keyup events).
        ActionChains(browser).key_down(Keys.ARROW_RIGHT).perform()
        if shots and episode == 2:  # with the right correction held and the reward shown
            browser.save_screenshot(str(ROOT / "docs" / "images" / "study-teaching.png"))
        keys = ActionChains(browser)
        keys.pause(0.25).key_up(Keys.ARROW_RIGHT).pause(0.1)
        keys.key_down(Keys.ARROW_LEFT).pause(0.25).key_up(Keys.ARROW_LEFT).perform()
        if episode > 0:
            _wait(browser, "#better" if episode == 1 else "#worse").click()
        if episode < 2:
            _wait(browser, "#continue").click()
    _wait(browser, "#q_tlx_mental")
    browser.find_element(By.ID, "q_comments").send_keys("fun")
    browser.find_element(By.ID, "submit").click()
    assert _wait(browser, "#code").text == "SOAP-4711"
    if shots:
        browser.get(f"{server.url}/admin?token={ADMIN}")
        _wait(browser, "#table tbody tr")
        browser.save_screenshot(str(ROOT / "docs" / "images" / "study-dashboard.png"))
    session = sorted((server.root / "sessions").glob("*.db"))[0]
    verify_session(session)
    s = read_session(session)
    assert len(s.episodes) == 3 and s.episodes[-1].green_light
    assert [e.preference for e in s.episodes] == [0, 1, -1]
    assert [e.index for e in s.episodes] == [0, 1, 2]  # the dropped episode 1 is not kept
    assert sum(e.n_corrections for e in s.episodes) > 0
    reward = soaprl.learn_reward(session)
    assert reward.w.shape[0] > 0
    result = soaprl.train("cartpole", reward=reward, episodes=3, eval_every=3, init_policy=session)
    assert len(result.runs) == 1
