"""Chapter 9 end to end in a real JupyterLab, in headless Chromium driven by Playwright.

The test starts its own JupyterLab on 127.0.0.1 in a temporary copy of the chapter (with
HANDOVER_TUTORIAL_TEST=1, so the chapter runs short), runs all cells, clicks a rating and then a comparison in
the rating panel, and checks that both answers reached the feedback log on disk and that the panel moved on
after each. Without Chromium it skips, except under CI (CI=true), where it fails.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest
from browser_support import CHROMIUM_ARGS, JupyterLab, require_chromium

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHAPTER = (
    Path(__file__).resolve().parents[1] / "notebooks" / "09_rate_it_yourself" / "09_rate_it_yourself.ipynb"
)
LOG_NAME = "feedback_log_mine.jsonl"  # the chapter's default log, in its working directory


def answers_in(log: Path) -> list[dict]:
    """The feedback lines of the chapter's log (episodes and the header left out)."""
    if not log.exists():
        return []
    lines = [json.loads(line) for line in log.read_text(encoding="utf-8").splitlines() if line.strip()]
    return [line for line in lines if line["kind"] not in ("header", "episode")]


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.fixture
def lab(tmp_path):
    require_chromium()  # skip (or, under CI, fail) before a JupyterLab is started for nothing
    work = tmp_path / "chapter"
    work.mkdir()
    shutil.copy(CHAPTER, work / CHAPTER.name)
    with JupyterLab(work, tmp_path / "jupyter-state", env={"HANDOVER_TUTORIAL_TEST": "1"}) as server:
        yield server


def test_rating_and_comparison_clicks_reach_the_log(lab, tmp_path):
    chromium = require_chromium()
    from playwright.sync_api import expect, sync_playwright

    log = lab.root / LOG_NAME
    screenshot = tmp_path / "failure.png"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        try:
            # ?reset: start from an empty workspace, whatever a previous run left.
            page.goto(lab.url(f"lab/tree/{CHAPTER.name}?reset"), timeout=60_000)
            page.wait_for_selector(".jp-NotebookPanel .jp-Cell", timeout=60_000)
            lab.wait_for_connected_kernel(timeout=60)
            page.locator(".lm-MenuBar-item", has_text="Run").first.click()
            # The item is found by the command it runs: its label stays "Run All Cells", but JupyterLab 4.7
            # gives it the role menuitemcheckbox where earlier versions said menuitem.
            run_all = page.locator('.lm-Menu-item[data-command="runmenu:run-all"]')
            expect(run_all).to_contain_text("Run All Cells")
            run_all.click()

            panel = page.locator(".handover-panel")
            expect(panel).to_be_visible(timeout=90_000)
            label = page.locator(".handover-episode-label")
            expect(label).to_contain_text("episode 0", timeout=10_000)
            replay = page.locator(".handover-replay")
            expect(replay).to_be_visible()
            # The replay plays once; "play again" gives the browser a new image, which it shows from the start.
            first_play = replay.get_attribute("src")
            page.locator(".handover-play-again").click()
            expect(replay).not_to_have_attribute("src", first_play or "", timeout=10_000)
            wait_for(lambda: replay.evaluate("img => img.complete && img.naturalWidth > 0") or None, 10,
                     "the replay's second play to load")
            # The first episode has nothing to compare with.
            expect(page.locator(".handover-better")).to_be_hidden()

            page.locator(".handover-rate-7").click()
            expect(label).to_contain_text("episode 1", timeout=60_000)
            expect(page.locator(".handover-status")).to_contain_text("rated episode 0: 7/10")
            assert {"kind": "rating", "episode_id": 0, "value": 7} in answers_in(log)

            # The keyboard goes on from the answer just given: the new episode's "7" has the focus, and four
            # Tabs (8, 9, 10, better) and Space answer without a mouse.
            better = page.locator(".handover-better")
            expect(better).to_be_enabled(timeout=10_000)
            expect(page.locator(".handover-panel .handover-rate-7")).to_be_focused(timeout=10_000)
            for _ in range(4):
                page.keyboard.press("Tab")
            expect(better).to_be_focused()
            page.keyboard.press("Space")
            expect(label).to_contain_text("episode 2", timeout=60_000)
            # An answer from the keyboard keeps the place too: the new episode's "better" has the focus.
            expect(page.locator(".handover-panel .handover-better")).to_be_focused(timeout=10_000)
            expect(page.locator(".handover-status")).to_contain_text("episode 1 better than episode 0")
            answers = wait_for(
                lambda: answers_in(log) if len(answers_in(log)) >= 2 else None, 10, "two answers"
            )
            assert answers == [
                {"kind": "rating", "episode_id": 0, "value": 7},
                {"kind": "preference", "better": 1, "worse": 0},
            ]
            expect(page.locator(".handover-error")).to_have_text("")
            # A narrow window (or 200% zoom): the rows wrap, and no button's text is cut off.
            page.set_viewport_size({"width": 600, "height": 1000})
            expect(page.locator(".handover-panel .handover-skip")).to_be_visible()
            cut = page.locator(".handover-panel button").evaluate_all(
                "buttons => buttons.filter(b => b.offsetParent !== null && b.scrollWidth > b.clientWidth)"
                ".map(b => b.textContent)")
            assert cut == [], f"buttons whose text is cut off at 600 px: {cut}"
        except BaseException:
            page.screenshot(path=str(screenshot), full_page=True)
            print(f"screenshot of the failure: {screenshot}")
            print(f"JupyterLab's log:\n{lab.server_log()}")
            raise
        finally:
            browser.close()
