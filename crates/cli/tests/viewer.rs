//! `mvassoc view` (issue 30): the viewer's data for a tiny hand-made run
//! (every box of identities.json exactly once, blank views said), bad input,
//! and, `#[ignore]`d because it needs Debian's chromium and chromedriver
//! (CI installs them: tools/ensure_chromium.sh), the pages in a real
//! browser: no console error, the slider and the arrow keys change the frame
//! shown, a click on an identity highlights exactly the boxes identities.json
//! gives it in that frame, the pair filter links exactly the identities seen
//! by both cameras, the ground truth marks exactly the wrong boxes, and a
//! screenshot of each page is written (`$CARGO_TARGET_TMPDIR/screenshots/`).
//!
//! The browser is `$MVASSOC_CHROMIUM` (default /usr/bin/chromium) driven by
//! `$MVASSOC_CHROMEDRIVER` (default `chromedriver` on the PATH), on loopback.

use fantoccini::actions::InputSource as _;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn mvassoc(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mvassoc")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The JSON of a `viewer_data.js`.
fn viewer_data(dir: &Path) -> serde_json::Value {
    let js = std::fs::read_to_string(dir.join("viewer_data.js")).unwrap();
    let body = js.trim().strip_prefix("window.MVASSOC_VIEWER = ").unwrap().strip_suffix(';').unwrap();
    serde_json::from_str(body).unwrap()
}

/// A box as text, whatever JSON number form it was written in.
fn box_text(b: &serde_json::Value) -> String {
    format!("{:?}", b.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<f64>>())
}

/// (frame, camera, id, box) of every box of an identities.json, as text.
fn identity_boxes(ids: &serde_json::Value) -> Vec<(u64, String, u64, String)> {
    let mut v = Vec::new();
    for f in ids["frames"].as_array().unwrap() {
        for p in f["people"].as_array().unwrap() {
            for (c, b) in p["boxes"].as_object().unwrap() {
                v.push((f["frame"].as_u64().unwrap(), c.clone(), p["id"].as_u64().unwrap(), box_text(b)));
            }
        }
    }
    v.sort();
    v
}

#[test]
fn a_hand_made_run_without_images_gives_every_box_once_on_blank_views() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    // 2 cameras, 3 frames; id 3 in both views, id 4 in camera 2 only (single-view), a fractional box.
    let ids = serde_json::json!({
        "method": "geometric", "cameras": [1, 2], "single_view_ids": [4],
        "frames": [
            {"frame": 0, "people": [{"id": 3, "ground": [10.0, 20.0], "boxes": {"1": [10, 20, 60, 180], "2": [400, 30, 440.5, 150]}}]},
            {"frame": 5, "people": [{"id": 3, "ground": [12.0, 21.0], "boxes": {"1": [12, 20, 62, 180]}},
                                    {"id": 4, "ground": null, "boxes": {"2": [0, 0, 5, 9]}}]},
            {"frame": 10, "people": [{"id": 3, "ground": [14.0, 22.0], "boxes": {"1": [14, 20, 64, 181], "2": [404, 30, 444, 151]}},
                                     {"id": 4, "ground": null, "boxes": {"2": [1, 0, 6, 9.25]}}]}
        ]});
    std::fs::write(run.join("identities.json"), serde_json::to_string_pretty(&ids).unwrap()).unwrap();
    let out = dir.path().join("viewer");
    let (ok, stdout, err) = mvassoc(&["view", "--run", s(&run), "--out", s(&out)]);
    assert!(ok, "view: {err}");
    assert!(stdout.contains("3 frames, 7 boxes, 0 images, ground truth no"), "{stdout}");
    assert!(err.contains("views are blank"), "the command says the views are blank: {err}");
    let data = viewer_data(&out);
    assert_eq!(data["images"], false);
    assert_eq!(data["truth"], false);
    assert!(data["notes"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().contains("views are blank")), "the page says so: {}", data["notes"]);
    // Every box of identities.json exactly once, with its id, camera, frame and coordinates.
    let mut seen = Vec::new();
    for f in data["frames"].as_array().unwrap() {
        assert!(f["images"].as_object().unwrap().is_empty(), "no image for a blank view");
        for p in f["people"].as_array().unwrap() {
            for (c, b) in p["boxes"].as_object().unwrap() {
                assert!(b["truth"].is_null());
                seen.push((f["frame"].as_u64().unwrap(), c.clone(), p["id"].as_u64().unwrap(), box_text(&b["b"])));
            }
        }
    }
    seen.sort();
    assert_eq!(seen, identity_boxes(&ids));
    assert_eq!(data["pairs"], serde_json::json!([[1, 2]]), "the pair filter offers the pair an identity spans");
    assert_eq!(data["single_view_ids"], serde_json::json!([4]));
    assert_eq!(data["image_size"], serde_json::json!([1920, 1080]));
    let page = std::fs::read_to_string(out.join("viewer.html")).unwrap();
    assert!(page.contains("<script src=\"viewer_data.js\"></script>") && page.contains("MVASSOC_VIEWER"), "the page reads its data");
    for network in ["src=\"http", "href=\"http", "url(http", "fetch(", "XMLHttpRequest", "import "] {
        assert!(!page.contains(network), "nothing fetched from the network: {network}");
    }
    assert!(!page.contains("{{"), "no placeholder left");
    assert!(!out.join("viewer_frames").exists());
    // Every second frame: frames 0 and 10, their boxes only, and said.
    let (ok, stdout, err) = mvassoc(&["view", "--run", s(&run), "--out", s(&out), "--every", "2"]);
    assert!(ok, "view --every: {err}");
    assert!(stdout.contains("2 frames, 5 boxes"), "{stdout}");
    let data = viewer_data(&out);
    let frames: Vec<u64> = data["frames"].as_array().unwrap().iter().map(|f| f["frame"].as_u64().unwrap()).collect();
    assert_eq!(frames, vec![0, 10]);
    assert!(data["notes"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().contains("2 of 3 frames")), "{}", data["notes"]);
}

#[test]
fn bad_runs_are_one_line_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let (ok, _, err) = mvassoc(&["view", "--run", s(&run)]);
    assert!(!ok && err.contains("identities.json: not found") && err.trim().lines().count() == 1, "{err}");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("identities.json"), "{\"method\": \"m\", \"cameras\": [1],\n \"frames\": [{\"frame\": 0, \"people\": [{\"id\": 1}]}]}").unwrap();
    let (ok, _, err) = mvassoc(&["view", "--run", s(&run)]);
    assert!(!ok && err.contains("identities.json") && err.contains("line 2") && err.trim().lines().count() == 1, "{err}");
    std::fs::write(run.join("identities.json"), "{\"method\": \"m\", \"cameras\": [1], \"frames\": []}").unwrap();
    std::fs::write(run.join("run.json"), "{\"tool\": 1}").unwrap();
    let (ok, _, err) = mvassoc(&["view", "--run", s(&run)]);
    assert!(!ok && err.contains("run.json") && err.trim().lines().count() == 1, "{err}");
    std::fs::remove_file(run.join("run.json")).unwrap();
    let (ok, _, err) = mvassoc(&["view", "--run", s(&run), "--dataset", s(&dir.path().join("nowhere"))]);
    assert!(!ok && err.contains("nowhere") && err.trim().lines().count() == 1, "{err}");
    let (ok, _, err) = mvassoc(&["view", "--run", s(&run), "--image-width", "8"]);
    assert!(!ok && err.contains("below 16") && err.trim().lines().count() == 1, "{err}");
    assert!(!run.join("viewer.html").exists(), "nothing half-written");
}

/// A 4-frame dataset, associated with the geometric method, and its viewer.
fn viewed_run(tmp: &Path) -> (PathBuf, PathBuf) {
    let ds = tmp.join("ds");
    let (ok, _, err) = mvassoc(&["synth", "--bodies", "mannequin", "--out", s(&ds), "--frames", "4", "--people", "14", "--size", "960x540", "--quiet"]);
    assert!(ok, "synth: {err}");
    let run = tmp.join("run");
    let (ok, _, err) = mvassoc(&["associate", "--dataset", s(&ds), "--method", "geometric", "--out", s(&run), "--mosaic", "none"]);
    assert!(ok, "associate: {err}");
    (ds, run)
}

/// chromedriver on a free loopback port, killed on drop.
struct Driver {
    child: Child,
    port: u16,
    /// The browser profile of the session (its processes are ended on drop).
    profile: Option<PathBuf>,
}

impl Driver {
    fn start() -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let bin = std::env::var("MVASSOC_CHROMEDRIVER").unwrap_or_else(|_| "chromedriver".into());
        let child = Command::new(&bin)
            .arg(format!("--port={port}"))
            .arg("--allowed-ips=127.0.0.1")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{bin}: cannot start chromedriver ({e}): install Debian's chromium and chromium-driver (tools/ensure_chromium.sh), or set MVASSOC_CHROMEDRIVER"));
        let t = Instant::now();
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(t.elapsed() < Duration::from_secs(20), "chromedriver did not listen on port {port}");
            std::thread::sleep(Duration::from_millis(50));
        }
        Self { child, port, profile: None }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // A test that panicked before closing its session leaves the browser
        // chromedriver started: end the processes of this test's profile.
        if let Some(profile) = &self.profile {
            let flag = format!("--user-data-dir={}", profile.display());
            for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
                let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else { continue };
                let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
                if pid != std::process::id() && cmdline.split(|&b| b == 0).any(|a| a == flag.as_bytes()) {
                    let _ = Command::new("kill").arg("-KILL").arg("--").arg(pid.to_string()).status();
                }
            }
        }
    }
}

/// chromedriver's browser console log (`goog:loggingPrefs`), read through
/// its log endpoint, which fantoccini has no method for.
#[derive(Debug)]
struct BrowserLog;

impl fantoccini::wd::WebDriverCompatibleCommand for BrowserLog {
    fn endpoint(&self, base: &url::Url, session: Option<&str>) -> Result<url::Url, url::ParseError> {
        base.join(&format!("session/{}/se/log", session.unwrap_or_default()))
    }
    fn method_and_body(&self, _: &url::Url) -> (http::Method, Option<String>) {
        (http::Method::POST, Some(r#"{"type": "browser"}"#.into()))
    }
}

/// The console entries at level SEVERE (errors) since the last read.
async fn console_errors(c: &fantoccini::Client) -> Vec<String> {
    let v = c.issue_cmd(BrowserLog).await.unwrap();
    v.as_array().unwrap().iter().filter(|e| e["level"] == "SEVERE").map(|e| e["message"].to_string()).collect()
}

async fn browser(driver: &mut Driver, profile: &Path) -> fantoccini::Client {
    driver.profile = Some(profile.to_path_buf());
    let chromium = std::env::var("MVASSOC_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    let caps = serde_json::json!({
        "goog:chromeOptions": {
            "binary": chromium,
            // As the machine's notes say: without the background-networking
            // flags Chromium keeps trying hosts this closed network refuses.
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--window-size=1600,1100", format!("--user-data-dir={}", profile.display())]
        },
        "goog:loggingPrefs": {"browser": "ALL"}
    });
    let caps = match caps {
        serde_json::Value::Object(m) => m,
        _ => unreachable!(),
    };
    fantoccini::ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{}", driver.port))
        .await
        .expect("a chromium session")
}

fn file_url(p: &Path) -> String {
    format!("file://{}", std::fs::canonicalize(p).unwrap().display())
}

/// Waits until the page says it shows `frame` (body[data-frame]).
async fn wait_frame(c: &fantoccini::Client, frame: u64) {
    let t = Instant::now();
    loop {
        let v = c.execute("return document.body.dataset.frame || null", vec![]).await.unwrap();
        if v.as_str() == Some(frame.to_string().as_str()) {
            return;
        }
        assert!(t.elapsed() < Duration::from_secs(10), "the page shows frame {v}, not {frame}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// (camera, box as [f64; 4]) of the rects matching a CSS selector.
async fn rects(c: &fantoccini::Client, css: &str) -> Vec<(String, u64, [f64; 4])> {
    let mut v = Vec::new();
    for e in c.find_all(fantoccini::Locator::Css(css)).await.unwrap() {
        let cam = e.attr("data-camera").await.unwrap().unwrap();
        let id: u64 = e.attr("data-id").await.unwrap().unwrap().parse().unwrap();
        let b: [f64; 4] = serde_json::from_str(&e.attr("data-box").await.unwrap().unwrap()).unwrap();
        v.push((cam, id, b));
    }
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v
}

async fn screenshot(c: &fantoccini::Client, name: &str) {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(name), c.screenshot().await.unwrap()).unwrap();
}

/// Per box (camera, id) of one frame of identities.json: whether its
/// association is right against the annotations (each box's person found by
/// its exact coordinates, as annotation boxes are written as read): every
/// other box of its identity is the same person, and no other identity
/// holds that person in another view.
fn expected_right(ds: &mvassoc_datasets::Dataset, frame: &serde_json::Value) -> BTreeMap<(String, u64), bool> {
    let ann = ds.annotations(mvassoc_datasets::FrameId(frame["frame"].as_u64().unwrap() as u32)).unwrap();
    let truth = |cam: &str, b: &serde_json::Value| -> Option<i64> {
        let c = mvassoc_datasets::CameraIndex(cam.parse::<usize>().unwrap() - 1);
        let b: Vec<f64> = b.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        ann.boxes_in(c)
            .into_iter()
            .find(|(_, g)| [g.xmin, g.ymin, g.xmax, g.ymax].iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9))
            .map(|(k, _)| ann.persons[k].person_id)
    };
    let people: Vec<(u64, BTreeMap<String, Option<i64>>)> = frame["people"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["id"].as_u64().unwrap(), p["boxes"].as_object().unwrap().iter().map(|(c, b)| (c.clone(), truth(c, b))).collect()))
        .collect();
    let mut out = BTreeMap::new();
    for (id, boxes) in &people {
        for (cam, t) in boxes {
            let own = boxes.iter().all(|(c, u)| c == cam || (t.is_some() && u == t));
            let apart = t.is_some() && people.iter().any(|(q, qb)| q != id && qb.iter().any(|(c, u)| c != cam && u == t));
            out.insert((cam.clone(), *id), own && !apart);
        }
    }
    out
}

#[test]
#[ignore = "needs Debian's chromium and chromium-driver (tools/ensure_chromium.sh); CI runs it"]
fn the_viewer_in_chromium_follows_the_slider_keys_clicks_pairs_and_ground_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let (ds_dir, run) = viewed_run(tmp.path());
    // One identity error the page must show: two identities swap their boxes in C1 of the second frame.
    let ids_path = run.join("identities.json");
    let mut ids: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&ids_path).unwrap()).unwrap();
    {
        let people = ids["frames"][1]["people"].as_array_mut().unwrap();
        let both: Vec<usize> = (0..people.len()).filter(|&k| people[k]["boxes"].get("1").is_some() && people[k]["boxes"].as_object().unwrap().len() >= 2).collect();
        assert!(both.len() >= 2, "two identities seen by C1 and another camera");
        let (a, b) = (both[0], both[1]);
        let ba = people[a]["boxes"]["1"].clone();
        let bb = people[b]["boxes"]["1"].clone();
        people[a]["boxes"]["1"] = bb;
        people[b]["boxes"]["1"] = ba;
    }
    std::fs::write(&ids_path, serde_json::to_string_pretty(&ids).unwrap()).unwrap();
    let (ok, stdout, err) = mvassoc(&["view", "--run", s(&run)]);
    assert!(ok, "view: {err}");
    assert!(stdout.contains("4 frames") && stdout.contains("28 images") && stdout.contains("ground truth yes"), "{stdout}");
    let ds = mvassoc_datasets::Dataset::open(&ds_dir, None).unwrap();
    let frames: Vec<u64> = ids["frames"].as_array().unwrap().iter().map(|f| f["frame"].as_u64().unwrap()).collect();
    let boxes_of = |t: usize| -> Vec<(String, u64, [f64; 4])> {
        let mut v = Vec::new();
        for p in ids["frames"][t]["people"].as_array().unwrap() {
            for (c, b) in p["boxes"].as_object().unwrap() {
                v.push((c.clone(), p["id"].as_u64().unwrap(), serde_json::from_value(b.clone()).unwrap()));
            }
        }
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v
    };

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut driver = Driver::start();
        let c = browser(&mut driver, &tmp.path().join("profile")).await;
        // The log is read for real: a page that logs an error shows in it.
        c.goto("data:text/html,<script>console.error('probe of the console log')</script>").await.unwrap();
        let probe = console_errors(&c).await;
        assert!(probe.iter().any(|m| m.contains("probe of the console log")), "the console log is read: {probe:?}");

        c.goto(&file_url(&run.join("viewer.html"))).await.unwrap();
        wait_frame(&c, frames[0]).await;
        assert_eq!(rects(&c, "rect.box").await, boxes_of(0), "frame 0's boxes, each once");
        let hrefs = c.execute("return [...document.querySelectorAll('svg image')].map(i => i.getAttribute('href'))", vec![]).await.unwrap();
        assert_eq!(hrefs.as_array().unwrap().len(), 7, "seven views with images");
        let loaded = c
            .execute("return [...document.querySelectorAll('svg image')].every(i => i.getBBox().width > 0)", vec![])
            .await
            .unwrap();
        assert_eq!(loaded, true);
        screenshot(&c, "viewer.png").await;

        // The slider, moved with the keyboard as a user would, shows the next frame.
        let slider = c.find(fantoccini::Locator::Id("slider")).await.unwrap();
        slider.send_keys(fantoccini::key::Key::Right.to_string().as_str()).await.unwrap();
        wait_frame(&c, frames[1]).await;
        assert_eq!(rects(&c, "rect.box").await, boxes_of(1), "the slider changed the boxes shown");
        let href = c.execute("return document.querySelector('svg image').getAttribute('href')", vec![]).await.unwrap();
        assert!(href.as_str().unwrap().ends_with(&format!("{:08}.jpg", frames[1])), "the slider changed the image: {href}");
        // Left and right on the page step the frames too.
        let body = c.find(fantoccini::Locator::Css("body")).await.unwrap();
        body.send_keys(fantoccini::key::Key::Right.to_string().as_str()).await.unwrap();
        wait_frame(&c, frames[2]).await;
        body.send_keys(fantoccini::key::Key::Left.to_string().as_str()).await.unwrap();
        wait_frame(&c, frames[1]).await;

        // A click on a box (one not covered by another at its centre) highlights
        // exactly that identity's boxes of this frame, in every view.
        let shown = boxes_of(1);
        let centre = |b: &[f64; 4]| ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
        let inside = |b: &[f64; 4], (x, y): (f64, f64)| b[0] <= x && x <= b[2] && b[1] <= y && y <= b[3];
        let (cam, id, _) = shown
            .iter()
            .filter(|(cam, id, b)| {
                let seen = shown.iter().filter(|(_, i, _)| i == id).count();
                seen >= 2 && !shown.iter().any(|(c2, i2, b2)| c2 == cam && i2 != id && inside(b2, centre(b)))
            })
            .max_by(|a, b| ((a.2[2] - a.2[0]) * (a.2[3] - a.2[1])).total_cmp(&((b.2[2] - b.2[0]) * (b.2[3] - b.2[1]))))
            .cloned()
            .expect("an identity seen twice with a box whose centre is its own");
        let css = format!("rect.box[data-camera=\"{cam}\"][data-id=\"{id}\"]");
        c.find(fantoccini::Locator::Css(&css)).await.unwrap().click().await.unwrap();
        let want: Vec<_> = shown.iter().filter(|(_, i, _)| *i == id).cloned().collect();
        assert_eq!(rects(&c, "rect.box.selected").await, want, "identity {id}'s boxes of frame {}, highlighted", frames[1]);
        assert_eq!(rects(&c, "rect.box.dim").await.len(), shown.len() - want.len(), "the others dimmed");
        let info = c.find(fantoccini::Locator::Id("info")).await.unwrap().text().await.unwrap();
        assert!(info.starts_with(&format!("Identity {id}")), "{info}");
        screenshot(&c, "viewer_selected.png").await;

        // A click on a dot of the map selects that identity too (one whose dot
        // is apart from the others, in the window).
        c.find(fantoccini::Locator::Id("clear")).await.unwrap().click().await.unwrap();
        assert_eq!(rects(&c, "rect.box.selected").await.len(), 0, "the selection is cleared");
        let mut dots = Vec::new();
        for p in ids["frames"][1]["people"].as_array().unwrap() {
            if let Some(g) = p["ground"].as_array() {
                let xy = c.execute("return window.mvassocViewer.mapPoint(arguments[0], arguments[1])", vec![g[0].clone(), g[1].clone()]).await.unwrap();
                dots.push((p["id"].as_u64().unwrap(), xy[0].as_f64().unwrap(), xy[1].as_f64().unwrap()));
            }
        }
        let (map_id, mx, my) = *dots
            .iter()
            .find(|(i, x, y)| *y < 1000.0 && dots.iter().all(|(j, u, v)| j == i || (x - u).hypot(y - v) > 20.0))
            .expect("a dot apart from the others");
        let mouse = fantoccini::actions::MouseActions::new("mouse".into())
            .then(fantoccini::actions::PointerAction::MoveTo { duration: None, x: mx.round(), y: my.round() })
            .then(fantoccini::actions::PointerAction::Down { button: fantoccini::actions::MOUSE_BUTTON_LEFT })
            .then(fantoccini::actions::PointerAction::Up { button: fantoccini::actions::MOUSE_BUTTON_LEFT });
        c.perform_actions(mouse).await.unwrap();
        assert_eq!(c.execute("return window.mvassocViewer.selected()", vec![]).await.unwrap(), map_id, "the map's dot selects its identity");
        let want: Vec<_> = shown.iter().filter(|(_, i, _)| *i == map_id).cloned().collect();
        assert_eq!(rects(&c, "rect.box.selected").await, want, "identity {map_id}, clicked on the map, highlighted in the views");

        // The ground truth: exactly the boxes whose association is wrong are red.
        c.find(fantoccini::Locator::Id("truth")).await.unwrap().click().await.unwrap();
        let right = expected_right(&ds, &ids["frames"][1]);
        let want_wrong: BTreeSet<(String, u64)> = right.iter().filter(|(_, ok)| !**ok).map(|(k, _)| k.clone()).collect();
        assert!(want_wrong.len() >= 4, "the swap makes at least its two identities' boxes wrong: {want_wrong:?}");
        let got_wrong: BTreeSet<(String, u64)> = rects(&c, "rect.box.wrong").await.into_iter().map(|(c, i, _)| (c, i)).collect();
        assert_eq!(got_wrong, want_wrong);
        assert_eq!(rects(&c, "rect.box.right").await.len(), right.len() - want_wrong.len());

        // The pair filter: C1 and another camera, one link per identity seen by both.
        let other = shown.iter().find(|(c2, i, _)| c2 != "1" && shown.iter().any(|(c1, i1, _)| c1 == "1" && i1 == i)).unwrap().0.clone();
        let pair = c.find(fantoccini::Locator::Id("pair")).await.unwrap();
        pair.select_by_value(&format!("1,{other}")).await.unwrap();
        let linked: BTreeSet<u64> = shown.iter().filter(|(c1, _, _)| c1 == "1").map(|x| x.1).filter(|i| shown.iter().any(|(c2, i2, _)| *c2 == other && i2 == i)).collect();
        let links = c.find_all(fantoccini::Locator::Css("line.link:not(.missed)")).await.unwrap();
        let mut got = BTreeSet::new();
        for l in &links {
            got.insert(l.attr("data-id").await.unwrap().unwrap().parse::<u64>().unwrap());
        }
        assert_eq!(links.len(), linked.len());
        assert_eq!(got, linked, "one link per identity in C1 and C{other}");
        assert_eq!(rects(&c, "rect.box").await.iter().filter(|(c2, _, _)| *c2 != "1" && *c2 != other).count(), 0, "only the pair's views");
        screenshot(&c, "viewer_pair.png").await;
        // The address holds what is shown; another address opens another view.
        let hash = c.execute("return location.hash", vec![]).await.unwrap();
        assert_eq!(hash, format!("#frame={}&id={map_id}&pair=1,{other}&truth=1", frames[1]));
        c.goto(&format!("{}#frame={}&id={id}", file_url(&run.join("viewer.html")), frames[2])).await.unwrap();
        wait_frame(&c, frames[2]).await;
        assert_eq!(c.execute("return window.mvassocViewer.selected()", vec![]).await.unwrap(), id);
        assert_eq!(rects(&c, "rect.box").await, boxes_of(2), "all views again, frame 2's boxes");
        let errors = console_errors(&c).await;
        assert!(errors.is_empty(), "console errors on viewer.html: {errors:?}");
        c.close().await.unwrap();
    });
}

#[test]
#[ignore = "needs Debian's chromium and chromium-driver (tools/ensure_chromium.sh) and XFeat's and CenterNet's weights; CI runs it"]
fn the_demo_report_in_chromium_opens_with_a_summary_loads_every_figure_and_links_the_viewer() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("demo");
    let cache = tmp.path().join("cache");
    let (ok, _, err) = mvassoc(&["demo", "--bodies", "mannequin", "--dir", s(&dir), "--frames", "1", "--people", "8", "--size", "640x360", "--no-live", "--cache-dir", s(&cache)]);
    assert!(ok, "demo: {err}");
    let report = dir.join("report");
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut driver = Driver::start();
        let c = browser(&mut driver, &tmp.path().join("profile")).await;
        c.goto(&file_url(&report.join("index.html"))).await.unwrap();
        let facts = c
            .execute(
                "const imgs = [...document.images];
                 return {
                   h1: document.querySelectorAll('h1').length,
                   first: document.querySelector('section').id,
                   tables: document.querySelectorAll('table').length,
                   captions: document.querySelectorAll('table > caption').length,
                   images: imgs.length,
                   broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src')),
                   figures_without_caption: [...document.querySelectorAll('figure')].filter(f => !f.querySelector('figcaption')).length,
                   dangling: [...document.querySelectorAll('nav a')].map(a => a.getAttribute('href')).filter(h => !document.getElementById(h.slice(1))),
                   summary: document.getElementById('summary').innerText,
                 };",
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(facts["h1"], 1, "one title");
        assert_eq!(facts["first"], "summary", "the summary comes first");
        assert!(facts["tables"].as_u64().unwrap() >= 8, "{facts}");
        assert_eq!(facts["tables"], facts["captions"], "every table has a caption");
        assert!(facts["images"].as_u64().unwrap() >= 18, "the heatmaps, the plot, the map, the mosaic, the figures: {facts}");
        assert_eq!(facts["broken"], serde_json::json!([]), "every figure loads");
        assert_eq!(facts["figures_without_caption"], 0);
        assert_eq!(facts["dangling"], serde_json::json!([]), "every link of the contents has its section");
        let summary = facts["summary"].as_str().unwrap();
        assert!(summary.contains("Dataset") && summary.contains("xfeat") && summary.contains("IDF1") && summary.contains("homography alone"), "{summary}");
        screenshot(&c, "index.png").await;
        let errors = console_errors(&c).await;
        assert!(errors.is_empty(), "console errors on index.html: {errors:?}");
        // The viewer, reached from the report as a reader would.
        c.find(fantoccini::Locator::LinkText("Open the viewer")).await.unwrap().click().await.unwrap();
        let frame = mvassoc_datasets::Dataset::open(&dir.join("dataset"), None).unwrap().frames[0].0 as u64;
        wait_frame(&c, frame).await;
        let n = c.find_all(fantoccini::Locator::Css("rect.box")).await.unwrap().len();
        assert!(n >= 8, "the demo's boxes are drawn: {n}");
        screenshot(&c, "viewer_demo.png").await;
        let errors = console_errors(&c).await;
        assert!(errors.is_empty(), "console errors on the demo's viewer.html: {errors:?}");
        c.close().await.unwrap();
    });
}

#[test]
fn with_detector_boxes_each_box_is_the_annotated_person_it_overlaps() {
    let tmp = tempfile::tempdir().unwrap();
    let ds_dir = tmp.path().join("ds");
    let (ok, _, err) = mvassoc(&["synth", "--bodies", "mannequin", "--out", s(&ds_dir), "--frames", "3", "--people", "12", "--size", "640x360", "--detections", "--quiet"]);
    assert!(ok, "synth: {err}");
    let boxes = ds_dir.join("detections_full_body");
    let run = tmp.path().join("run");
    let (ok, _, err) = mvassoc(&["associate", "--dataset", s(&ds_dir), "--boxes", s(&boxes), "--method", "geometric", "--out", s(&run), "--mosaic", "none"]);
    assert!(ok, "associate: {err}");
    let (ok, stdout, err) = mvassoc(&["view", "--run", s(&run), "--image-width", "160"]);
    assert!(ok, "view: {err}");
    assert!(stdout.contains("ground truth yes"), "{stdout}");
    let data = viewer_data(&run);
    let ds = mvassoc_datasets::Dataset::open(&ds_dir, None).unwrap();
    // Who the simulated detector drew each box from (sources/, -1: a false alarm).
    let sources = mvassoc_datasets::Detections::read_dir(&boxes.join("sources"), 7, 0.0).unwrap();
    let (mut checked, mut all) = (0, 0);
    for f in data["frames"].as_array().unwrap() {
        let frame = mvassoc_datasets::FrameId(f["frame"].as_u64().unwrap() as u32);
        let ann = ds.annotations(frame).unwrap();
        let mut view_boxes: BTreeMap<String, Vec<(mvassoc_geometry::PixelBox, Option<i64>)>> = BTreeMap::new();
        for p in f["people"].as_array().unwrap() {
            for (c, b) in p["boxes"].as_object().unwrap() {
                let v: Vec<f64> = b["b"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
                view_boxes.entry(c.clone()).or_default().push((mvassoc_geometry::PixelBox { xmin: v[0], ymin: v[1], xmax: v[2], ymax: v[3] }, b["truth"].as_i64()));
            }
        }
        for (c, dets) in &view_boxes {
            let cam = mvassoc_datasets::CameraIndex(c.parse::<usize>().unwrap() - 1);
            let gt = ann.boxes_in(cam);
            for (d, truth) in dets {
                all += 1;
                let src = sources
                    .in_frame(cam, frame)
                    .iter()
                    .find(|s| (s.bbox.xmin - d.xmin).abs() < 1e-6 && (s.bbox.ymin - d.ymin).abs() < 1e-6 && (s.bbox.xmax - d.xmax).abs() < 1e-6)
                    .map(|s| s.track_id)
                    .expect("every box has its source");
                let over: Vec<i64> = gt.iter().filter(|(_, g)| g.iou(d) >= 0.5).map(|(k, _)| ann.persons[*k].person_id).collect();
                // Unambiguous cases only: one annotated box at IoU ≥ 0.5 (the source's,
                // and no other detection of the view also over it), or none for a false alarm.
                if src >= 0 && over == [src] {
                    let g = gt.iter().find(|(k, _)| ann.persons[*k].person_id == src).unwrap().1;
                    if dets.iter().filter(|(e, _)| e.iou(&g) >= 0.5).count() == 1 {
                        assert_eq!(*truth, Some(src), "camera {c}, frame {}: a box drawn from person {src}", frame.0);
                        checked += 1;
                    }
                } else if src < 0 && over.is_empty() {
                    assert_eq!(*truth, None, "camera {c}, frame {}: a false alarm", frame.0);
                    checked += 1;
                }
            }
        }
    }
    assert!(all > 50 && checked * 10 >= all * 9, "{checked} of {all} boxes unambiguous: the check must cover most boxes");
}
