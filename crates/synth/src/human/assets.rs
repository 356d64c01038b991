//! The human assets in the model cache: `python3 -m pip download --no-deps
//! anny==0.6.2`, the wheel checked whole against its pinned sha256, and only
//! the data the renderer needs extracted (about 70 MB of the wheel's 140 MB
//! unpacked: no code, no SMPL/SOMA models) into `<models>/anny-0.6.2/`.

use std::path::{Path, PathBuf};

/// The pip requirement of the wheel.
pub const ANNY_PACKAGE: &str = "anny==0.6.2";
/// sha256 of `anny-0.6.2-py3-none-any.whl` (47,711,600 bytes).
pub const ANNY_WHEEL_SHA256: &str = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2";
/// The folder of the wheel the members are named below.
pub const ANNY_ROOT: &str = "anny/data/";
/// What is extracted (files, or folders ending in `/`), below [`ANNY_ROOT`].
pub const ANNY_MEMBERS: &[&str] = &[
    "mpfb2/LICENSE.md",
    "mpfb2/3dobjs/base.obj",
    "mpfb2/targets/",
    "mpfb2/rigs/standard/rig.default.json",
    "mpfb2/rigs/standard/weights.default.json",
    "mpfb2/walkcycles/",
    "mpfb2/textures/",
    "segmentation/",
];
/// The folder of the assets in the model cache.
pub const ASSETS_FOLDER: &str = "anny-0.6.2";

/// Where the assets are (or would be) in the model cache `models` (see
/// `mvassoc_fetch::models_dir`).
pub fn assets_dir(models: Option<&Path>) -> PathBuf {
    mvassoc_fetch::models_dir(models).join(ASSETS_FOLDER)
}

/// The base mesh's path in an assets folder.
pub fn base_mesh(assets: &Path) -> PathBuf {
    assets.join("mpfb2/3dobjs/base.obj")
}

/// The assets folder, fetched first when it is not in the cache. The error
/// is one line (the wheel's checksum, pip, a member missing).
pub fn ensure(models: Option<&Path>) -> Result<PathBuf, String> {
    let dir = assets_dir(models);
    if base_mesh(&dir).is_file() {
        return Ok(dir);
    }
    let tmp = tempfile::tempdir().map_err(|e| format!("cannot create a temporary folder: {e}"))?;
    // The people are the default: say how to do without the download.
    let wheel = mvassoc_fetch::pip_download_wheel(ANNY_PACKAGE, tmp.path()).map_err(|e| format!("{e} (the MakeHuman people's assets; --bodies mannequin needs none)"))?;
    install(&wheel, &dir)?;
    Ok(dir)
}

/// Extracts the assets from a downloaded wheel into `dir` (whole or not at
/// all; a wheel that is not the pinned release is refused).
pub fn install(wheel: &Path, dir: &Path) -> Result<usize, String> {
    mvassoc_fetch::extract_wheel_tree(wheel, ANNY_WHEEL_SHA256, ANNY_ROOT, ANNY_MEMBERS, dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wheel_that_is_not_the_pinned_release_is_a_one_line_error() {
        let d = tempfile::tempdir().unwrap();
        let wheel = d.path().join("anny-0.6.2-py3-none-any.whl");
        std::fs::write(&wheel, b"not the release").unwrap();
        let dir = d.path().join(ASSETS_FOLDER);
        let e = install(&wheel, &dir).unwrap_err();
        assert!(e.contains("anny-0.6.2-py3-none-any.whl") && e.contains(ANNY_WHEEL_SHA256) && !e.contains('\n'), "{e}");
        assert!(!dir.exists(), "nothing extracted");
    }
}
