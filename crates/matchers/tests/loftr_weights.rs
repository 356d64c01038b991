//! LoFTR checkpoint loading and configuration.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use mvassoc_matchers::loftr::{check_state_dict, expected_tensors, read_checkpoint, Loftr, LoftrConfig};
use mvassoc_matchers::MatchError;

fn dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/matchers/loftr")
}

#[test]
fn default_config_is_kornia_default_cfg() {
    // kornia 0.9.2 `default_cfg`, as JSON
    let j = r#"{"backbone_type": "ResNetFPN", "resolution": [8, 2], "fine_window_size": 5,
      "fine_concat_coarse_feat": true, "resnetfpn": {"initial_dim": 128, "block_dims": [128, 196, 256]},
      "coarse": {"d_model": 256, "d_ffn": 256, "nhead": 8, "layer_names": ["self", "cross", "self", "cross",
        "self", "cross", "self", "cross"], "attention": "linear", "temp_bug_fix": false},
      "match_coarse": {"thr": 0.2, "border_rm": 2, "match_type": "dual_softmax", "dsmax_temperature": 0.1,
        "skh_iters": 3, "skh_init_bin_score": 1.0, "skh_prefilter": true, "train_coarse_percent": 0.4,
        "train_pad_num_gt_min": 200},
      "fine": {"d_model": 128, "d_ffn": 128, "nhead": 8, "layer_names": ["self", "cross"], "attention": "linear"}}"#;
    assert_eq!(LoftrConfig::from_json_str(j).unwrap(), LoftrConfig::default());
    // a partial file keeps the defaults
    let c = LoftrConfig::from_json_str(r#"{"match_coarse": {"thr": 0.5}, "coarse": {"temp_bug_fix": true}}"#).unwrap();
    assert_eq!(c.match_coarse.thr, 0.5);
    assert!(c.coarse.temp_bug_fix);
    assert_eq!(c.coarse.d_model, 256);
    assert!(LoftrConfig::from_json_str(r#"{"match_coarse": {"match_type": "sinkhorn"}}"#).is_err());
    // the outdoor model has the parameter count of kornia's LoFTR (11.56 M)
    let n: usize = expected_tensors(&c).unwrap().iter().map(|(_, s)| s.iter().product::<usize>()).sum();
    assert_eq!(n, 11_568_160); // kornia state dict, num_batches_tracked excluded
}

#[test]
fn plain_and_lightning_checkpoints_load() {
    let cfg = LoftrConfig::from_json_file(&dir().join("config.json")).unwrap();
    let plain = read_checkpoint(&dir().join("loftr_random.pt")).unwrap();
    check_state_dict(&plain, &cfg).unwrap();
    Loftr::load(&dir().join("loftr_random.pt"), cfg.clone(), &Device::Cpu).unwrap();
    // Lightning-style file (`state_dict` with a `matcher.` prefix, optimizer states, callbacks,
    // schedulers), written by tools/loftr_fixtures.py next to the plain one (both committed).
    let l = dir().join("loftr_random_lightning.ckpt");
    {
        let sd = read_checkpoint(&l).unwrap();
        assert_eq!(sd.len(), plain.len());
        for (k, v) in &plain {
            let w = &sd[k];
            let d = (v.to_dtype(DType::F32).unwrap() - w.to_dtype(DType::F32).unwrap()).unwrap().abs().unwrap();
            assert_eq!(d.flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap_or(0.0), 0.0);
        }
        let a = Loftr::load(&l, cfg.clone(), &Device::Cpu).unwrap();
        let b = Loftr::load(&dir().join("loftr_random.pt"), cfg, &Device::Cpu).unwrap();
        use mvassoc_matchers::Matcher;
        assert_eq!(a.fingerprint(), b.fingerprint());
    }
    // a Lightning file that also pickles a custom object: a clear error naming the converter
    let o = dir().join("loftr_random_lightning_objects.ckpt");
    {
        let MatchError::Weights(msg) = read_checkpoint(&o).expect_err("must fail") else { panic!() };
        eprintln!("{msg}");
        assert!(msg.contains("tools/loftr_convert_ckpt.py") && !msg.contains('\n'), "{msg}");
    }
}

#[test]
fn mismatched_state_dict_lists_everything() {
    let cfg = LoftrConfig::from_json_file(&dir().join("config.json")).unwrap();
    let mut sd: HashMap<String, Tensor> = read_checkpoint(&dir().join("loftr_random.pt")).unwrap();
    sd.remove("backbone.conv1.weight");
    sd.remove("loftr_fine.layers.1.merge.weight");
    sd.insert("coarse_matching.bin_score".into(), Tensor::zeros(1, DType::F32, &Device::Cpu).unwrap());
    sd.insert("fine_preprocess.down_proj.bias".into(), Tensor::zeros(7, DType::F32, &Device::Cpu).unwrap());
    let e = Loftr::from_state_dict(sd, cfg, &Device::Cpu).err().expect("must fail");
    let MatchError::Weights(msg) = e else { panic!("wrong error kind") };
    eprintln!("{msg}");
    assert!(msg.contains("2 missing: backbone.conv1.weight, loftr_fine.layers.1.merge.weight"));
    assert!(msg.contains("1 unexpected: coarse_matching.bin_score"));
    assert!(msg.contains("fine_preprocess.down_proj.bias: file [7], model [24]"));
    // the full outdoor config does not fit the reduced weights
    let sd = read_checkpoint(&dir().join("loftr_random.pt")).unwrap();
    assert!(check_state_dict(&sd, &LoftrConfig::default()).is_err());
}
