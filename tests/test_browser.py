"""The notebooks as a person opens them: JupyterLab from the venv, `table_sim.ipynb` opened in headless
Chromium (Debian's chromium and chromium-driver, driven by Selenium), every cell run with the project's
kernel from JupyterLab's Run menu, and the rendered table read back and photographed.

It runs on a copy of the committed notebooks and of the quick profile's results, so nothing in the
repository is written. `make test` installs the browser (`make test-deps`, as root); on a machine without
it this test is skipped, naming what is missing and that command (under CI it fails).
"""

import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from conftest import missing_system

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: minutes of CPU or many processes


REPO = Path(__file__).resolve().parents[1]
CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    """JupyterLab on localhost with a token, serving a copy of notebooks/ and results/quick/."""
    shutil.copytree(REPO / "notebooks", tmp_path / "notebooks")
    shutil.copytree(REPO / "results" / "quick", tmp_path / "results" / "quick")
    token, port = secrets.token_hex(16), free_port()
    command = [
        sys.executable, "-m", "jupyterlab", "--no-browser", f"--ServerApp.port={port}", "--ServerApp.ip=127.0.0.1",
        f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={tmp_path}", "--ServerApp.open_browser=False", "--allow-root",
    ]  # fmt: skip
    # Its own HOME: no user settings, workspaces or cookies come in, none are left behind. One setting of
    # its own: no news or update prompt over the table in the screenshot.
    news = tmp_path / ".jupyter/lab/user-settings/@jupyterlab/apputils-extension/notification.jupyterlab-settings"
    news.parent.mkdir(parents=True)
    news.write_text('{"fetchNews": "false", "checkForUpdates": false}')
    with (tmp_path / "lab.log").open("w") as log:
        env = {**os.environ, "HOME": str(tmp_path)}
        server = subprocess.Popen(command, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(120):
            try:
                urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=1)
                break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail(f"JupyterLab did not answer on {url}:\n{(tmp_path / 'lab.log').read_text()[-2000:]}")
        yield url, token, tmp_path
    finally:
        server.terminate()
        server.wait(timeout=30)


@pytest.fixture
def browser():
    missing = [str(path) for path in (CHROMIUM, CHROMEDRIVER) if not path.is_file()]
    if missing:
        missing_system(
            f"no browser for this test: {', '.join(missing)} missing (Debian's chromium, chromium-driver)",
            "make test-deps",
        )
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for argument in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1600,1200"):
        options.add_argument(argument)
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def test_table_sim_runs_in_jupyterlab_and_shows_ours_beside_the_paper(lab, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ready
    from selenium.webdriver.support.ui import WebDriverWait

    url, token, root = lab
    wait = WebDriverWait(browser, 180)
    browser.get(f"{url}/lab/tree/notebooks/table_sim.ipynb?token={token}")
    wait.until(ready.presence_of_element_located((By.CSS_SELECTOR, ".jp-NotebookPanel .jp-Cell")))
    # The kernel named in the notebook (python3: ipykernel, this venv's interpreter) starts and goes idle.
    wait.until(
        lambda driver: "Idle" in driver.find_element(By.CSS_SELECTOR, ".jp-StatusBar-Widget, #jp-main-statusbar").text
    )
    browser.find_element(By.XPATH, "//li[contains(@class, 'lm-MenuBar-item')][.//div[text()='Run']]").click()
    wait.until(
        ready.element_to_be_clickable(
            (By.XPATH, "//li[contains(@class, 'lm-Menu-item')][.//div[text()='Run All Cells']]")
        )
    ).click()

    def table_text(driver) -> str:
        return " ".join(cell.text for cell in driver.find_elements(By.CSS_SELECTOR, ".jp-OutputArea-output"))

    wait.until(lambda driver: "paper: 100 ± 0" in table_text(driver) and "ours: " in table_text(driver))
    text = table_text(browser)
    assert "Scale quick" in text and "not reproducible" in text
    assert not browser.find_elements(By.CSS_SELECTOR, "[data-mime-type='application/vnd.jupyter.stderr']"), (
        "a cell failed"
    )
    shot = root / "table_sim.png"
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 20_000
    # The figure the notebook wrote, in the copy's results, not the repository's.
    assert (root / "results" / "quick" / "figures" / "table_sim" / "table_sim.png").is_file()


def test_a_committed_page_opens_with_its_linked_stylesheet(browser):
    """A rendered page as a person opens it from a clone: its styles come from the linked notebooks/page.css."""
    page = REPO / "results/quick/figures/table_sim/table_sim.html"
    browser.get(page.as_uri())
    theme = "return getComputedStyle(document.documentElement).getPropertyValue('--jp-layout-color0').trim()"
    assert browser.execute_script(theme) == "white", "the lab theme's variables are not defined: no stylesheet"
    assert browser.execute_script("return getComputedStyle(document.querySelector('.jp-Cell')).paddingLeft") == "5px"
    assert "paper: 100" in browser.find_element("css selector", ".jp-OutputArea-output table").text
