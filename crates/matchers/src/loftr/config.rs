//! LoFTR configuration, mirroring `default_cfg` of kornia's `kornia/feature/loftr/loftr.py`
//! (kornia 0.9.x). A JSON file with kornia's keys (any subset) selects another configuration;
//! keys that are absent keep kornia's default (the outdoor model).

use serde::{Deserialize, Serialize};

/// `config["resnetfpn"]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ResNetFpnConfig {
    pub initial_dim: usize,
    pub block_dims: Vec<usize>,
}

impl Default for ResNetFpnConfig {
    fn default() -> Self {
        Self { initial_dim: 128, block_dims: vec![128, 196, 256] }
    }
}

/// `config["coarse"]` and `config["fine"]` (LocalFeatureTransformer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TransformerConfig {
    pub d_model: usize,
    pub d_ffn: usize,
    pub nhead: usize,
    pub layer_names: Vec<String>,
    pub attention: String,
    /// Only read for the coarse transformer (position encoding).
    pub temp_bug_fix: bool,
}

impl TransformerConfig {
    pub fn coarse_default() -> Self {
        Self {
            d_model: 256,
            d_ffn: 256,
            nhead: 8,
            layer_names: ["self", "cross"].repeat(4).into_iter().map(String::from).collect(),
            attention: "linear".into(),
            temp_bug_fix: false,
        }
    }
    pub fn fine_default() -> Self {
        Self {
            d_model: 128,
            d_ffn: 128,
            nhead: 8,
            layer_names: vec!["self".into(), "cross".into()],
            attention: "linear".into(),
            temp_bug_fix: false,
        }
    }
}

impl Default for TransformerConfig {
    fn default() -> Self {
        Self::coarse_default()
    }
}

/// `config["match_coarse"]`. The training-only keys are kept so that a kornia config
/// round-trips; they have no effect at inference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MatchCoarseConfig {
    pub thr: f64,
    pub border_rm: usize,
    pub match_type: String,
    pub dsmax_temperature: f64,
    pub skh_iters: usize,
    pub skh_init_bin_score: f64,
    pub skh_prefilter: bool,
    pub train_coarse_percent: f64,
    pub train_pad_num_gt_min: usize,
}

impl Default for MatchCoarseConfig {
    fn default() -> Self {
        Self {
            thr: 0.2,
            border_rm: 2,
            match_type: "dual_softmax".into(),
            dsmax_temperature: 0.1,
            skh_iters: 3,
            skh_init_bin_score: 1.0,
            skh_prefilter: true,
            train_coarse_percent: 0.4,
            train_pad_num_gt_min: 200,
        }
    }
}

fn fine_default() -> TransformerConfig {
    TransformerConfig::fine_default()
}

/// The whole LoFTR configuration (kornia's `default_cfg`, the outdoor model, by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LoftrConfig {
    pub backbone_type: String,
    pub resolution: [usize; 2],
    pub fine_window_size: usize,
    pub fine_concat_coarse_feat: bool,
    pub resnetfpn: ResNetFpnConfig,
    pub coarse: TransformerConfig,
    pub match_coarse: MatchCoarseConfig,
    #[serde(default = "fine_default")]
    pub fine: TransformerConfig,
}

impl Default for LoftrConfig {
    fn default() -> Self {
        Self {
            backbone_type: "ResNetFPN".into(),
            resolution: [8, 2],
            fine_window_size: 5,
            fine_concat_coarse_feat: true,
            resnetfpn: ResNetFpnConfig::default(),
            coarse: TransformerConfig::coarse_default(),
            match_coarse: MatchCoarseConfig::default(),
            fine: TransformerConfig::fine_default(),
        }
    }
}

impl LoftrConfig {
    /// kornia's `default_cfg` (outdoor).
    pub fn outdoor() -> Self {
        Self::default()
    }

    /// Parse a JSON configuration with kornia's keys.
    pub fn from_json_str(s: &str) -> Result<Self, String> {
        let c: Self = serde_json::from_str(s).map_err(|e| format!("LoFTR config: {e}"))?;
        c.validate()?;
        Ok(c)
    }

    pub fn from_json_file(path: &std::path::Path) -> Result<Self, String> {
        let s = std::fs::read_to_string(path)
            .map_err(|e| format!("LoFTR config {}: {e}", path.display()))?;
        Self::from_json_str(&s)
    }

    /// Reject what this port does not implement (kornia raises for these as well, or they are
    /// training-only options).
    pub fn validate(&self) -> Result<(), String> {
        if self.backbone_type != "ResNetFPN" {
            return Err(format!("LoFTR config: backbone_type {} not supported", self.backbone_type));
        }
        if self.resolution != [8, 2] {
            return Err(format!(
                "LoFTR config: resolution {:?} not supported (only (8, 2), the ResNetFPN_8_2 of every \
                 released model)",
                self.resolution
            ));
        }
        if self.resnetfpn.block_dims.len() != 3 {
            return Err("LoFTR config: resnetfpn.block_dims needs 3 entries".into());
        }
        if self.resnetfpn.initial_dim != self.resnetfpn.block_dims[0] {
            return Err("LoFTR config: resnetfpn.initial_dim must equal block_dims[0] (layer1 has no \
                        downsample branch)"
                .into());
        }
        if self.coarse.d_model != self.resnetfpn.block_dims[2] {
            return Err("LoFTR config: coarse.d_model must equal resnetfpn.block_dims[2]".into());
        }
        if self.fine.d_model != self.resnetfpn.block_dims[0] {
            return Err("LoFTR config: fine.d_model must equal resnetfpn.block_dims[0]".into());
        }
        for (n, t) in [("coarse", &self.coarse), ("fine", &self.fine)] {
            if t.attention != "linear" {
                return Err(format!("LoFTR config: {n}.attention {} not supported (linear only)", t.attention));
            }
            if t.nhead == 0 || t.d_model % t.nhead != 0 {
                return Err(format!("LoFTR config: {n}.d_model must be a multiple of {n}.nhead"));
            }
            if let Some(l) = t.layer_names.iter().find(|l| *l != "self" && *l != "cross") {
                return Err(format!("LoFTR config: {n}.layer_names: unknown layer {l}"));
            }
        }
        if self.match_coarse.match_type != "dual_softmax" {
            return Err(format!(
                "LoFTR config: match_coarse.match_type {} not supported (dual_softmax only)",
                self.match_coarse.match_type
            ));
        }
        if self.fine_window_size % 2 != 1 {
            return Err("LoFTR config: fine_window_size must be odd".into());
        }
        if !self.fine_concat_coarse_feat {
            // supported: the fine preprocessing then only unfolds
        }
        Ok(())
    }
}
