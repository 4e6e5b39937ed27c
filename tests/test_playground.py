"""The playground page, end to end in headless Chromium against the real server: the viewer
(orbit, zoom, controls, download, mesh upload, statistics), its errors, the color converter.

Screenshots go to tmp_path; with ZRASTER_SCREENSHOTS=DIR they are also written to DIR."""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
from pathlib import Path
from urllib.parse import unquote

import httpx
import numpy as np
import pytest

import zraster

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

# The bytes of a blob: URL the page made, as base64 (a blob URL is readable only in its page).
READ_BLOB = """
const done = arguments[arguments.length - 1];
fetch(arguments[0]).then((r) => r.arrayBuffer()).then((buffer) => {
  const bytes = new Uint8Array(buffer); let s = "";
  for (let i = 0; i < bytes.length; i += 32768) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 32768));
  done(btoa(s));
});
"""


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
                 f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1400,950"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
    yield driver
    driver.quit()


def screenshot(browser, tmp_path, name):
    browser.save_screenshot(str(tmp_path / name))
    if os.environ.get("ZRASTER_SCREENSHOTS"):
        Path(os.environ["ZRASTER_SCREENSHOTS"]).mkdir(parents=True, exist_ok=True)
        shutil.copy(tmp_path / name, Path(os.environ["ZRASTER_SCREENSHOTS"]) / name)


def by_id(browser, name):
    from selenium.webdriver.common.by import By
    return browser.find_element(By.ID, name)


def wait(browser, condition, seconds=30):
    from selenium.webdriver.support.ui import WebDriverWait
    return WebDriverWait(browser, seconds, poll_frequency=0.05).until(lambda d: condition())


def frames(browser) -> int:
    return int(by_id(browser, "image").get_attribute("data-frames") or 0)


def settled(browser) -> bool:
    """Nothing in flight and nothing waiting: what is shown is the editor's newest scene."""
    return by_id(browser, "viewer").get_attribute("data-busy") == "0"


def open_page(server, browser, example="spheres_colored_lights"):
    from selenium.webdriver.support.ui import Select

    browser.get(server + "/")
    wait(browser, lambda: frames(browser) >= 1 and settled(browser))
    if Select(by_id(browser, "example")).first_selected_option.get_attribute("value") != example:
        shown = frames(browser)
        Select(by_id(browser, "example")).select_by_value(example)
        wait(browser, lambda: frames(browser) > shown and settled(browser))


def editor_scene(browser) -> dict:
    return json.loads(by_id(browser, "scene").get_attribute("value"))


def set_editor(browser, text):
    """Types the scene as a user would (one input event), then waits for it to be rendered or refused."""
    browser.execute_script("arguments[0].value = arguments[1];"
                           "arguments[0].dispatchEvent(new Event('input', {bubbles: true}))", by_id(browser, "scene"), text)


def shown_bytes(browser, element="image", attribute="src") -> bytes:
    url = by_id(browser, element).get_attribute(attribute)
    assert url.startswith("blob:")
    return base64.b64decode(browser.execute_async_script(READ_BLOB, url))


def shown_image(browser) -> np.ndarray:
    return zraster.decode(shown_bytes(browser))


def stretched_depth(server, scene) -> np.ndarray:
    """What the page shows of ?aov=depth: nearest surface 0, farthest 224, nothing drawn 255."""
    answer = httpx.post(server + "/render?aov=depth", content=json.dumps(scene), headers={"Content-Type": "application/json"})
    depth = zraster.decode(answer.content).astype(np.float64).reshape(scene["height"], scene["width"])
    drawn = depth < 65535
    near, far = depth[drawn].min(), depth[drawn].max()
    gray = np.where(drawn, np.floor((depth - near) * 224 / (far - near) + 0.5), 255).astype(np.uint8)
    return np.repeat(gray[..., None], 3, axis=2)


def test_before_the_first_image_there_is_no_broken_image_and_there_is_a_favicon(server, browser):
    browser.execute_cdp_cmd("Network.enable", {})
    browser.execute_cdp_cmd("Network.setBlockedURLs", {"urls": ["*/render*"]})  # no image can come
    browser.get(server + "/")
    wait(browser, lambda: by_id(browser, "render-error").text != "")
    assert '"width": 640' in by_id(browser, "scene").get_attribute("value")  # the first example
    image = by_id(browser, "image")
    assert image.get_attribute("src") in (None, "")
    assert not image.is_displayed()  # an <img> without a source shows nothing, not a broken icon
    assert "the server did not answer" in by_id(browser, "render-error").text
    icon = browser.execute_script("return document.querySelector('link[rel=icon]').href")
    assert icon.startswith("data:image/svg+xml,")  # in the page: no request for /favicon.ico, no 404
    svg = unquote(icon.split(",", 1)[1])
    assert svg.startswith("<svg") and svg.endswith("</svg>")
    assert browser.execute_async_script(  # and the browser draws it
        "const done = arguments[1], img = new Image(); img.onload = () => done(img.naturalWidth > 0);"
        "img.onerror = () => done(false); img.src = arguments[0];", icon)


def test_the_first_example_is_shown_with_its_statistics_in_words(server, browser, tmp_path):
    open_page(server, browser)
    scene = editor_scene(browser)
    expected = zraster.render_result(scene)
    np.testing.assert_array_equal(shown_image(browser), expected.image)
    s = expected.stats
    words = by_id(browser, "stats-words").text
    assert f"{s.triangles_rasterized:,} of {s.triangles_in:,} triangles drawn, {s.triangles_culled:,} back faces culled" in words
    assert f"{s.samples_shaded:,} samples shaded" in words
    legend = by_id(browser, "stage-legend").text
    for stage in ("parse", "setup", "cull", "raster", "shade", "resolve", "encode"):
        assert f"{stage} " in legend
    bars = browser.execute_script("return [...document.querySelectorAll('#stage-bar span')].map(s => parseFloat(s.style.width))")
    assert len(bars) == 7 and abs(sum(bars) - 100) < 0.5
    screenshot(browser, tmp_path, "stats.png")


def test_a_two_second_drag_orbits_the_camera_and_shows_new_images_as_it_goes(server, browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    open_page(server, browser)
    before = editor_scene(browser)["camera"]
    assert (editor_scene(browser)["width"], editor_scene(browser)["height"]) == (640, 400)
    shown = frames(browser)
    drag = ActionChains(browser, duration=0).move_to_element(by_id(browser, "viewer")).click_and_hold()
    for _ in range(40):  # 40 moves 50 ms apart: a 2 s drag to the right and a little down
        drag.move_by_offset(6, 1).pause(0.05)
    drag.perform()
    during = frames(browser) - shown
    screenshot(browser, tmp_path, "orbiting.png")
    ActionChains(browser, duration=0).release().perform()
    print(f"{during} new images shown during a 2 s drag")
    assert during >= 8, f"{during} new images during a 2 s drag"

    wait(browser, lambda: settled(browser))
    after = editor_scene(browser)["camera"]
    assert after["target"] == before["target"] and after["fov_y_deg"] == before["fov_y_deg"]
    assert after["eye"][0] < before["eye"][0] - 1  # dragged right: the eye went round to the left
    distance = lambda c: math.dist(c["eye"], c["target"])  # noqa: E731
    assert distance(after) == pytest.approx(distance(before), rel=1e-3)
    np.testing.assert_array_equal(shown_image(browser), zraster.render(editor_scene(browser)))

    shown = frames(browser)  # the wheel zooms: toward the target, and the image follows
    ActionChains(browser).scroll_to_element(by_id(browser, "viewer")).perform()
    browser.execute_script("arguments[0].dispatchEvent(new WheelEvent('wheel', {deltaY: -200, bubbles: true, cancelable: true}))",
                           by_id(browser, "viewer"))
    wait(browser, lambda: frames(browser) > shown and settled(browser))
    zoomed = editor_scene(browser)["camera"]
    assert distance(zoomed) == pytest.approx(distance(after) * math.exp(-0.3), rel=1e-3)
    np.testing.assert_array_equal(shown_image(browser), zraster.render(editor_scene(browser)))

    shown = frames(browser)  # and the keyboard: an arrow turns the camera, the distance stays
    by_id(browser, "viewer").send_keys(Keys.ARROW_LEFT)
    wait(browser, lambda: frames(browser) > shown and settled(browser))
    turned = editor_scene(browser)["camera"]
    assert turned["eye"] != zoomed["eye"] and distance(turned) == pytest.approx(distance(zoomed), rel=1e-3)


def test_an_error_marks_its_field_in_the_editor_and_greys_the_stale_image(server, browser, tmp_path):
    open_page(server, browser)
    good = by_id(browser, "scene").get_attribute("value")
    doc = editor_scene(browser)
    doc["objects"][1]["material"]["ka"] = -1
    set_editor(browser, json.dumps(doc, indent=2))
    wait(browser, lambda: by_id(browser, "render-error").text != "" and settled(browser))
    assert by_id(browser, "render-error").text == "422: objects[1].material.ka: must be >= 0, got -1"
    marked = browser.execute_script("return [...document.querySelectorAll('#scene-highlight mark')].map(m => m.textContent)")
    assert marked == ['"ka": -1']
    text = by_id(browser, "scene").get_attribute("value")  # the mark is at the second object's ka
    offset = browser.execute_script("return document.querySelector('#scene-highlight').textContent.indexOf('\"ka\": -1')")
    assert offset == text.index('"ka": -1') and text.count('"ka": -1') == 1
    assert "stale" in by_id(browser, "image").get_attribute("class").split()
    assert by_id(browser, "stale-note").is_displayed()
    assert "stale" in by_id(browser, "stats").get_attribute("class").split()  # its statistics too
    screenshot(browser, tmp_path, "error.png")

    set_editor(browser, '{"width": 64,\n "height": 64,\n "objects": [}')  # a syntax error: its line and column
    wait(browser, lambda: "invalid JSON" in by_id(browser, "render-error").text and settled(browser))
    assert browser.execute_script("return document.querySelector('#scene-highlight mark').textContent") == "}"

    shown = frames(browser)
    set_editor(browser, good)  # mended: the image is current again and nothing is marked
    wait(browser, lambda: frames(browser) > shown and settled(browser))
    assert "stale" not in by_id(browser, "image").get_attribute("class").split()
    assert by_id(browser, "render-error").text == ""
    assert browser.execute_script("return document.querySelectorAll('#scene-highlight mark').length") == 0


def test_the_controls_write_the_scene_and_choose_what_is_shown_and_downloaded(server, browser):
    from selenium.webdriver.support.ui import Select

    open_page(server, browser, "shading_phong")
    for control, value in (("shading", "flat"), ("cull", "none"), ("samples", "4"), ("encoding", "linear"),
                           ("specular", "phong"), ("depth", "incremental")):
        shown = frames(browser)
        Select(by_id(browser, control)).select_by_value(value)
        wait(browser, lambda: frames(browser) > shown and settled(browser))
        assert str(editor_scene(browser)["render"][control]) == value
    scene = editor_scene(browser)
    np.testing.assert_array_equal(shown_image(browser), zraster.render(scene))

    shown = frames(browser)
    Select(by_id(browser, "aov")).select_by_value("faces")
    wait(browser, lambda: frames(browser) > shown and settled(browser))
    np.testing.assert_array_equal(shown_image(browser), zraster.render_result(scene, debug_faces=True).image)

    shown = frames(browser)  # depth: the server's 16-bit buffer, stretched from the nearest surface to the farthest
    Select(by_id(browser, "aov")).select_by_value("depth")
    wait(browser, lambda: frames(browser) > shown and settled(browser))
    assert "Depth: black at the nearest surface" in by_id(browser, "aov-note").text
    np.testing.assert_array_equal(shown_image(browser)[..., :3], stretched_depth(server, scene))

    Select(by_id(browser, "aov")).select_by_value("color")
    wait(browser, lambda: settled(browser))
    Select(by_id(browser, "format")).select_by_value("exr")
    by_id(browser, "download").click()
    wait(browser, lambda: (by_id(browser, "download-link").get_attribute("download") or "").endswith(".exr"))
    assert by_id(browser, "download-link").get_attribute("download") == "shading_phong.exr"
    exr = shown_bytes(browser, "download-link", "href")
    assert exr[:4] == b"\x76\x2f\x31\x01"  # OpenEXR's magic number
    linear = zraster.decode(exr, "exr")
    np.testing.assert_allclose(linear, zraster.render_result(scene, linear=True).linear, atol=1e-6)


def test_an_uploaded_mesh_file_is_added_to_the_scene_and_sent_with_it(server, browser, tmp_path):
    open_page(server, browser, "shading_phong")
    shown = frames(browser)
    by_id(browser, "mesh-file").send_keys(str(EXAMPLES / "ball.obj"))
    wait(browser, lambda: frames(browser) > shown and settled(browser))
    ball = {"ball.obj": (EXAMPLES / "ball.obj").read_bytes()}
    scene = editor_scene(browser)  # the example was not edited: the mesh is seen alone, in its light
    assert [o["mesh"] for o in scene["objects"]] == [{"file": "ball.obj"}]
    assert scene["lights"] == json.loads((EXAMPLES / "shading_phong.json").read_text())["lights"]
    assert "ball.obj" in by_id(browser, "files").text
    np.testing.assert_array_equal(shown_image(browser), zraster.render(zraster.load(scene, files=ball)))

    scene["objects"][0]["transform"] = {"translate": [-1.2, 0, 0]}  # an edited scene keeps its objects
    set_editor(browser, json.dumps(scene, indent=2))
    wait(browser, lambda: settled(browser))
    shown = frames(browser)
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    by_id(browser, "mesh-file").send_keys(str(tmp_path / "tri.obj"))
    wait(browser, lambda: frames(browser) > shown and settled(browser))
    scene = editor_scene(browser)
    assert [o["mesh"] for o in scene["objects"]] == [{"file": "ball.obj"}, {"file": "tri.obj"}]
    both = {**ball, "tri.obj": (tmp_path / "tri.obj").read_bytes()}
    np.testing.assert_array_equal(shown_image(browser), zraster.render(zraster.load(scene, files=both)))


def test_the_color_converter_shows_a_swatch_and_says_when_a_color_is_outside_srgb(server, browser, tmp_path):
    from selenium.webdriver.support.ui import Select

    open_page(server, browser)

    def convert(source, target, text):
        Select(by_id(browser, "from")).select_by_value(source)
        Select(by_id(browser, "to")).select_by_value(target)
        values = by_id(browser, "values")
        values.clear()
        values.send_keys(text)
        browser.execute_script("arguments[0].textContent = ''", by_id(browser, "converted"))
        by_id(browser, "convert").click()
        wait(browser, lambda: by_id(browser, "converted").text or by_id(browser, "convert-error").text)

    convert("rgb", "yiq", "1 1 1")
    assert by_id(browser, "converted").text == "1 0 0"
    assert by_id(browser, "swatch").value_of_css_property("background-color") == "rgba(255, 255, 255, 1)"
    assert "Outside" not in by_id(browser, "gamut").text

    convert("wavelength", "xyz", "520")  # a spectral green: no sRGB color is that saturated
    want = zraster.convert([[520]], "wavelength", "xyz")[0]
    assert by_id(browser, "converted").text == " ".join(f"{x:.6f}".rstrip("0").rstrip(".") for x in want)
    assert by_id(browser, "gamut").text.startswith("Outside the sRGB gamut")
    wait(browser, lambda: by_id(browser, "diagram").get_attribute("src"))  # and where it is on the xy diagram
    drawn = httpx.post(server + "/convert/diagram", json={"from": "wavelength", "values": [[520]]})
    wait(browser, lambda: shown_bytes(browser, "diagram") == drawn.content)
    screenshot(browser, tmp_path, "converter.png")

    convert("rgb", "lab", "1 zero 0")
    assert by_id(browser, "convert-error").text == 'values: "zero" is not a number'
    assert not by_id(browser, "diagram").is_displayed()
