"""The one launch of a real headless Chromium for the browser tests (Debian's chromium driven by
Selenium through Debian's chromedriver; ``make browser`` installs them). A missing browser,
driver or selenium FAILS the test with the command to run; it never skips."""
import os

import pytest

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"


def fail_without(path, what):
    if not os.access(path, os.X_OK):
        pytest.fail(f"{what} not found at {path}: run `make browser` (apt-get install chromium "
                    "chromium-driver xvfb)", pytrace=False)


def launch(flags, page_load_timeout: float = 30):
    """A started headless Chromium with ``flags``; the caller quits it."""
    fail_without(CHROMIUM, "Chromium")
    fail_without(CHROMEDRIVER, "chromedriver")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError as e:
        pytest.fail(f"selenium is not installed ({e}): pip install -e '.[test]'", pytrace=False)
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in flags:
        opts.add_argument(flag)
    try:
        driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    except Exception as e:  # noqa: BLE001 - any failure to start is the reason to report
        pytest.fail(f"headless Chromium did not start: {type(e).__name__}: {e}", pytrace=False)
    driver.set_page_load_timeout(page_load_timeout)
    return driver
