"""The documentation site builds with `mkdocs build --strict` and renders in headless Chromium.

Chromium and its driver are Debian's packages (`apt-get install chromium chromium-driver`, which
.ci/run does); the site is served from 127.0.0.1 so that the search's web worker can load its index.
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support import expected_conditions
from selenium.webdriver.support.ui import WebDriverWait

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

# CI installs the browser (.ci/run), so there a missing one fails; elsewhere the tests say what to install.
if not os.environ.get("CI") and not (Path(CHROMIUM).is_file() and Path(DRIVER).is_file()):
    pytest.skip("needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)",
                allow_module_level=True)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The site built into a temporary folder and served over HTTP; yields its base URL."""
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    build = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
                           cwd=ROOT, capture_output=True, text=True, env=env, check=False)  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    handler = functools.partial(_QuietHandler, directory=str(out))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture(scope="module")
def browser() -> Iterator[webdriver.Chrome]:
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,1000"):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def _open(browser: webdriver.Chrome, url: str) -> None:
    browser.get(url)
    WebDriverWait(browser, 20).until(lambda b: b.execute_script("return document.readyState") == "complete")
    assert "404" not in browser.title


def _images(browser: webdriver.Chrome) -> list[dict]:
    """Every image of the page's article, with whether it loaded and decoded."""
    return browser.execute_script(
        "return [...document.querySelectorAll('article img')].map("
        "i => ({src: i.currentSrc, ok: i.complete && i.naturalWidth > 0, w: i.naturalWidth}));"
    )


@pytest.mark.parametrize(
    ("path", "heading", "min_images"),
    [
        ("/", "thymio-swarm", 1),  # the home page, with the GIF of a swarm
        ("/distribute/", "Distribute", 1),  # a task page
        ("/results/", "Results", 3),  # figures generated from the results files
        ("/reference/api-env/", "API: thymio_swarm_env", 0),  # generated from the docstrings
    ],
)
def test_page_renders_with_its_images(site: str, browser: webdriver.Chrome, path: str, heading: str,
                                      min_images: int) -> None:  # fmt: skip
    _open(browser, site + path)
    assert browser.find_element(By.CSS_SELECTOR, "article h1").text.strip() == heading
    images = _images(browser)
    assert len(images) >= min_images, images
    assert all(i["ok"] for i in images), [i for i in images if not i["ok"]]


def test_api_page_documents_make_vec_env(site: str, browser: webdriver.Chrome) -> None:
    _open(browser, site + "/reference/api-env/")
    doc = browser.find_element(By.ID, "thymio_swarm_env.envs.torchrl.make_vec_env")
    text = doc.find_element(By.XPATH, "./ancestor::div[contains(@class, 'doc-function')]").text
    assert "num_envs" in text and "rows" in text  # the signature and the docstring's Args


def test_search_finds_make_vec_env(site: str, browser: webdriver.Chrome) -> None:
    _open(browser, site + "/")
    box = WebDriverWait(browser, 10).until(
        expected_conditions.element_to_be_clickable((By.CSS_SELECTOR, "input.md-search__input"))
    )
    box.click()
    box.send_keys("make_vec_env")
    WebDriverWait(browser, 30).until(lambda b: b.find_elements(By.CSS_SELECTOR, ".md-search-result__item a"))
    links = [a.get_attribute("href") for a in browser.find_elements(By.CSS_SELECTOR, ".md-search-result__item a")]
    assert any("/reference/api-env/" in h for h in links), links
    assert any("/vec_env/" in h for h in links), links
