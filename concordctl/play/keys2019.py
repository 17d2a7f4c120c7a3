"""Play a 2019 player's recorded actions through the game page, one key press per tick:
``python -m concordctl.play.keys2019 --url http://127.0.0.1:8000 --partner zoo:cramped_room/script-all``.

Headless Chromium (Debian's ``chromium`` and ``chromium-driver``, through Selenium) opens the page;
a listener on the page's ``game-tick`` event dispatches, after every state the server sends, the
keydown of the player's next recorded action (none for STAY), so the server reads it at the next
tick as it reads a person's key. The layout of the served game must be the recorded game's.
Prints the final score the page showed and saves screenshots.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

KEYS = {0: "ArrowUp", 1: "ArrowDown", 2: "ArrowRight", 3: "ArrowLeft", 4: None, 5: " "}
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage")


def chromium(chromium_path: str = "/usr/bin/chromium", driver_path: str = "/usr/bin/chromedriver",
             size: tuple[int, int] = (800, 700)):
    """Headless Chromium with a fresh profile and no background network traffic."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="concordctl-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium_path
    for flag in FLAGS + (f"--window-size={size[0]},{size[1]}", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(driver_path), options=opts)
    quit_browser = driver.quit

    def quit_and_clean() -> None:  # the fresh profile goes with the browser
        try:
            quit_browser()
        finally:
            shutil.rmtree(profile, ignore_errors=True)

    driver.quit = quit_and_clean
    return driver


def _wait(cond, timeout: float):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise TimeoutError("the page did not get there in time")


def main(argv=None) -> None:
    from selenium.webdriver.common.by import By

    from concordctl.envs.overcooked import human_data as hd

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--partner", required=True, help="the lobby's partner id, e.g. zoo:cramped_room/script-all")
    ap.add_argument("--layout", default="cramped_room")
    ap.add_argument("--split", default="test")
    ap.add_argument("--game", type=int, default=0, help="index of the recorded game in the split")
    ap.add_argument("--seat", type=int, default=1, help="whose actions (seat 0 or 1 of the recorded game)")
    ap.add_argument("--screenshots", type=Path, default=Path("."))
    args = ap.parse_args(argv)
    game = hd.load_games(args.split, args.layout)[args.game]
    seq = [KEYS[int(a)] for a in game.actions[:, args.seat]]
    d = chromium()
    try:
        d.get(args.url + "/")
        sel = f'button.partner[data-id="{args.partner}"]'
        _wait(lambda: d.find_elements(By.CSS_SELECTOR, sel), 60)
        d.execute_script("""
          const seq = arguments[0]; let i = 0; window.pressed = 0;
          document.addEventListener("game-tick", () => {
            const k = seq[i++];
            if (k) { document.dispatchEvent(new KeyboardEvent("keydown", {key: k, bubbles: true})); window.pressed++; }
          });""", seq)
        d.find_element(By.CSS_SELECTOR, sel).click()
        phase = lambda: d.execute_script("return document.body.dataset.phase || ''")  # noqa: E731
        _wait(lambda: phase() == "running", 60)
        args.screenshots.mkdir(parents=True, exist_ok=True)
        shots, t0 = 0, time.monotonic()
        while phase() == "running":
            time.sleep(0.5)
            if time.monotonic() - t0 > 10 * (shots + 1):
                d.save_screenshot(str(args.screenshots / f"keys2019_{shots}.png"))
                shots += 1
        _wait(lambda: phase() == "ended", 60)
        d.save_screenshot(str(args.screenshots / "keys2019_final.png"))
        print(f"{args.split} game {args.game} ({game.run}, worker {game.worker}), seat {args.seat}: the page showed "
              f"a final score of {d.find_element(By.ID, 'final-score').text}; {d.execute_script('return window.pressed')}"
              f" keys pressed; game {d.execute_script('return document.body.dataset.game')}")
    finally:
        d.quit()


if __name__ == "__main__":
    main()
