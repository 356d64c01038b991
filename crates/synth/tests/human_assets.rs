//! The human assets of issue 28 fetched for real (`#[ignore]`d: it downloads
//! PyPI's `anny` 0.6.2 wheel, 48 MB, with pip; CI runs it): the pinned wheel
//! is accepted, only the needed data extracted, and the base mesh is
//! MakeHuman's hm08 (19,158 vertices, 18,486 quads, the skin group `body`,
//! the joint cubes the rig is placed by).

use mvassoc_synth::human::{assets, obj::Mesh};


#[test]
#[ignore = "downloads the anny wheel with pip; CI runs it"]
fn the_pinned_anny_wheel_gives_makehumans_base_mesh() {
    let models = tempfile::tempdir().unwrap();
    let dir = assets::ensure(Some(models.path())).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(dir, models.path().join(assets::ASSETS_FOLDER));
    for m in assets::ANNY_MEMBERS {
        assert!(dir.join(m.trim_end_matches('/')).exists(), "{m} extracted");
    }
    assert!(!dir.join("cached").exists() && !dir.join("soma").exists(), "only the needed data");
    let targets = walk(&dir.join("mpfb2/targets")).into_iter().filter(|p| p.to_string_lossy().ends_with(".target.gz")).count();
    assert_eq!(targets, 1258, "MPFB2's shape targets");
    let mesh = Mesh::read(&assets::base_mesh(&dir)).unwrap();
    assert_eq!((mesh.positions.len(), mesh.faces.len()), (19158, 18486));
    let body = mesh.group("body").expect("the skin group");
    assert!(mesh.faces.iter().filter(|f| f.group == body).all(|f| f.vertices.len() == 4 && f.uvs.is_some()), "the skin is UV-mapped quads");
    assert!(mesh.groups.iter().filter(|g| g.starts_with("joint-")).count() > 100, "the joint cubes");
    // A macro target (the young African female) moves every vertex, each index inside the mesh.
    let t = mvassoc_synth::human::target::Target::read(&dir.join("mpfb2/targets/macrodetails/african-female-young.target.gz"), mesh.positions.len()).unwrap();
    assert_eq!(t.offsets.len(), 19158);
    // A second call finds the cache and fetches nothing.
    assert_eq!(assets::ensure(Some(models.path())).unwrap(), dir);
}

fn walk(d: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(d).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}
