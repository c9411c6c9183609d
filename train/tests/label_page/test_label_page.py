"""The labelling page of `hde-train label DIR --serve` in a real browser
(Debian's chromium through chromedriver and selenium): on a small dataset
recorded by `hde run --record-tracks` and labelled from motion, three labels
are set (one by dragging the arrow, one by turning with the arrow keys, one
by accepting the automatic label) and one crop is rejected; after a reload
the page shows them, and the dataset on disk holds exactly those: four rows
in manual.csv with their verdicts, who and when, and index.csv carrying the
three directions and no label for the rejected crop. A screenshot of the
page goes to target/label-page.png."""

import csv
import itertools
import json
import math
import os
import re
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.support.ui import WebDriverWait

ROOT = Path(__file__).resolve().parents[3]
TARGET = ROOT / "target" / "release"
HDE = Path(os.environ.get("HDE_BIN", TARGET / "hde"))
HDE_TRAIN = Path(os.environ.get("HDE_TRAIN_BIN", TARGET / "hde-train"))
CHROMIUM = Path(os.environ.get("CHROMIUM", "/usr/bin/chromium"))
CHROMEDRIVER = Path(os.environ.get("CHROMEDRIVER", "/usr/bin/chromedriver"))
_counter = itertools.count()


def record(tmp_path):
    """Two short synthetic tracks recorded by the pipeline, motion-labelled."""
    n = next(_counter)
    config = tmp_path / "hde.toml"
    config.write_text(f'[instance]\nprefix = "lp{os.getpid()}_{n}"\n'
                      f'iceoryx2_prefix = "hdelp{os.getpid()}x{n}_"\n')
    data = tmp_path / "rec"
    iox = f"hdelp{os.getpid()}x{n}_"
    try:
        for frames in ("40", "30"):
            subprocess.run([str(HDE), "run", "--quiet", "--frames", frames, "--record-tracks",
                            str(data), "--config", str(config)],
                           cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    finally:
        # iceoryx2's node counter of the private domain is all that stays.
        for f in Path("/dev/shm").glob(f"{iox}*.global_mgmt"):
            f.unlink()
    left = [f for d in ("/dev/shm", "/tmp/iceoryx2") if Path(d).is_dir()
            for f in Path(d).rglob(f"{iox}*")]
    assert not left, left
    subprocess.run([str(HDE_TRAIN), "label", str(data), "--from-motion"],
                   cwd=ROOT, check=True, capture_output=True)
    return data


@pytest.fixture
def server(tmp_path):
    for p, how in [(HDE, "make build"), (HDE_TRAIN, "make build"),
                   (CHROMIUM, "make label-page-test (Debian chromium)"),
                   (CHROMEDRIVER, "make label-page-test (Debian chromium-driver)")]:
        assert p.is_file(), f"{p} is missing: {how}"
    data = record(tmp_path)
    proc = subprocess.Popen([str(HDE_TRAIN), "label", str(data), "--serve", "127.0.0.1:0",
                             "--who", "selenium"],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    m = re.search(r"on (http://127\.0\.0\.1:\d+/)", line)
    assert m, f"no address in {line!r}"
    yield data, m.group(1)
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture
def browser(tmp_path):
    o = webdriver.ChromeOptions()
    o.binary_location = str(CHROMIUM)
    for a in ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--window-size=1400,1000", f"--user-data-dir={tmp_path / 'chromium'}"]:
        o.add_argument(a)
    # The driver is named, so selenium's manager never looks for one online.
    os.environ["SE_OFFLINE"] = "true"
    d = webdriver.Chrome(options=o, service=Service(executable_path=str(CHROMEDRIVER)))
    yield d
    d.quit()


def ready(d):
    WebDriverWait(d, 20).until(lambda d: d.find_element(By.TAG_NAME, "body")
                               .get_attribute("data-ready") == "1")


def changes(d):
    return int(d.find_element(By.ID, "strip").get_attribute("data-changes") or 0)


def wait_changes(d, n):
    WebDriverWait(d, 10).until(lambda d: changes(d) >= n,
                               f"change {n} not made: {d.find_element(By.ID, 'status').text}")


def track(url, seq):
    with urllib.request.urlopen(f"{url}api/track?sequence={seq}") as r:
        return json.load(r)["crops"]


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def norm(d):
    d = (d + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


def test_labels_set_on_the_page_are_on_disk_and_survive_a_reload(server, browser):
    data, url = server
    d = browser
    d.get(url)
    ready(d)
    crops = track(url, 0)
    # The recorder may drop a crop under load: what matters is that there
    # are enough, and an automatic label to accept after the first three.
    assert len(crops) >= 10, len(crops)
    auto = next((i for i, c in enumerate(crops) if c["label"] and i > 3), None)
    assert auto is not None, "no motion label on the recorded track"

    body = d.find_element(By.TAG_NAME, "body")

    # 1. Crop 0: drag from the centre up and to the right: 45°.
    big = d.find_element(By.ID, "big")
    ActionChains(d).move_to_element(big).click_and_hold().move_by_offset(100, -100) \
        .release().perform()
    wait_changes(d, 1)

    # 2. Crop 1: two steps counter-clockwise from its label (or from 0°), Enter.
    d.find_elements(By.CSS_SELECTOR, ".tile")[1].click()
    base = crops[1]["label"]["theta_deg"] if crops[1]["label"] else 0.0
    body.send_keys(Keys.ARROW_LEFT, Keys.ARROW_LEFT, Keys.ENTER)
    wait_changes(d, 2)

    # 3. Crop 2, after the advance: rejected with x.
    body.send_keys("x")
    wait_changes(d, 3)

    # 4. The automatic label of crop `auto`, accepted with `a`.
    d.find_elements(By.CSS_SELECTOR, ".tile")[auto].click()
    body.send_keys("a")
    wait_changes(d, 4)

    # 5. The next track by key, then back: the page follows.
    body.send_keys("]")
    WebDriverWait(d, 10).until(lambda d: "sequence 1" in d.find_element(By.ID, "title").text)

    d.refresh()
    ready(d)
    progress = d.find_element(By.ID, "progress")
    assert progress.get_attribute("data-checked") == "4"
    d.save_screenshot(str(ROOT / "target" / "label-page.png"))

    want = {
        crops[0]["file"]: ("set", 45.0),
        crops[1]["file"]: ("set", norm(base + 45.0)),
        crops[2]["file"]: ("rejected", None),
        crops[auto]["file"]: ("accepted", crops[auto]["label"]["theta_deg"]),
    }
    manual = read_csv(data / "manual.csv")
    assert sorted(r["file"] for r in manual) == sorted(want)
    for r in manual:
        verdict, theta = want[r["file"]]
        assert r["verdict"] == verdict, r
        assert r["who"] == "selenium", r
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", r["when"]), r
        if theta is None:
            assert r["theta_image_deg"] == "", r
        else:
            assert abs(norm(float(r["theta_image_deg"]) - theta)) < 0.6, (r, theta)
    index = {r["file"]: r["theta_image"] for r in read_csv(data / "index.csv")}
    for f, (verdict, theta) in want.items():
        if theta is None:
            assert index[f] == "", f
        else:
            assert abs(norm(math.degrees(float(index[f])) - theta)) < 0.6, (f, index[f], theta)
    # Nothing else changed: every other crop keeps the labeller's label.
    others = [c for c in crops if c["file"] not in want]
    for c in others:
        have = index[c["file"]]
        if c["label"]:
            assert abs(norm(math.degrees(float(have)) - c["label"]["theta_deg"])) < 0.1, c
        else:
            assert have == "", c
    assert not list(data.glob("*.part"))


def test_changes_come_only_as_json_from_the_page_itself(server):
    data, url = server
    file = track(url, 0)[0]["file"]
    body = json.dumps({"file": file, "action": "reject", "who": "x"}).encode()
    for headers, status in [({"Content-Type": "text/plain"}, 415),
                            ({"Content-Type": "application/json", "Host": "evil.example:80"}, 403)]:
        req = urllib.request.Request(f"{url}api/label", data=body, headers=headers)
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req)
        assert e.value.code == status
    assert not (data / "manual.csv").exists()
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(f"{url}img?file=../tracks.csv")
    assert e.value.code == 404
