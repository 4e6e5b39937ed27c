"""The playground page, end to end in headless Chromium: render an example, convert a color."""

from __future__ import annotations

import base64
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import zraster

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture
def browser(tmp_path):
    if not (CHROMIUM and DRIVER):  # make test installs both (scripts/install-system-deps.sh)
        pytest.fail("chromium and chromedriver are needed: run scripts/install-system-deps.sh")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,1000"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
    yield driver
    driver.quit()


def test_render_an_example_and_convert_a_color(server, browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    browser.get(server + "/")
    wait = WebDriverWait(browser, 30)
    wait.until(lambda d: len(Select(d.find_element(By.ID, "example")).options) >= 5)
    Select(browser.find_element(By.ID, "example")).select_by_value("shading_phong")
    browser.find_element(By.ID, "render").click()
    wait.until(lambda d: d.find_element(By.ID, "image").get_attribute("data-rendered") == "shading_phong")
    src = browser.find_element(By.ID, "image").get_attribute("src")
    assert src.startswith("data:image/png;base64,")
    shown = zraster.decode(base64.b64decode(src.split(",", 1)[1]))
    np.testing.assert_array_equal(shown, zraster.render(EXAMPLES / "shading_phong.json"))
    assert "samples_shaded" in browser.find_element(By.ID, "stats").text
    browser.save_screenshot(str(tmp_path / "playground.png"))

    values = browser.find_element(By.ID, "values")
    values.clear()
    values.send_keys("1 1 1")
    browser.find_element(By.ID, "convert").click()
    wait.until(lambda d: d.find_element(By.ID, "converted").text != "")
    assert browser.find_element(By.ID, "converted").text == "1 0 0"

    scene = browser.find_element(By.ID, "scene")  # a bad scene shows the service's message
    browser.execute_script("arguments[0].value = arguments[1]", scene, json.dumps({"width": 0}))
    browser.find_element(By.ID, "render").click()
    wait.until(lambda d: d.find_element(By.ID, "render-error").text != "")
    assert "422: width: must be 1 .. 32768" in browser.find_element(By.ID, "render-error").text
