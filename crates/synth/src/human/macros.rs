//! MakeHuman's macro modifiers: a body is described by a few sliders
//! (gender, age, muscle, weight, height, proportions and a race mix), and
//! each slider blends between the targets named at its ends. The rules are
//! those of `mpfb2/targets/macrodetails/macro.json` (the parts of each
//! slider and their end targets) and of MakeHuman 1.1's macro modifiers
//! (`apps/humanmodifier.py`, `MacroModifier`): a target named by several
//! sliders, such as `universal-female-young-averagemuscle-averageweight`,
//! gets the product of their end weights.

use std::path::{Path, PathBuf};

use super::target::Target;

/// A body's macro sliders, each in 0..=1 as MakeHuman's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Macros {
    /// 0 female, 1 male.
    pub gender: f64,
    /// The age slider: 0 one year, 0.1875 eleven, 0.5 twenty-five, 1 ninety
    /// (see [`Macros::age_years`]).
    pub age: f64,
    pub muscle: f64,
    pub weight: f64,
    /// Beyond the height the other sliders give: 0.5 none, 0 shortest, 1 tallest.
    pub height: f64,
    /// 0.5 none, 1 ideal, 0 uncommon.
    pub proportions: f64,
    /// African, Asian, Caucasian shares (summing to 1).
    pub race: [f64; 3],
}

impl Default for Macros {
    /// MakeHuman's default human (and the rig's `default_position`s).
    fn default() -> Self {
        Self { gender: 0.5, age: 0.5, muscle: 0.5, weight: 0.5, height: 0.5, proportions: 0.5, race: [1.0 / 3.0; 3] }
    }
}

/// The races in the order of [`Macros::race`], as the target files name them.
pub const RACES: [&str; 3] = ["african", "asian", "caucasian"];

/// The weights of a slider's end names at `value`: between the two ends of
/// the part `value` falls in, linearly (`parts` are `(from, to, low, high)`,
/// an empty name meaning "no target").
fn blend(value: f64, parts: &[(f64, f64, &'static str, &'static str)]) -> Vec<(&'static str, f64)> {
    let v = value.clamp(0.0, 1.0);
    let &(a, b, low, high) = parts.iter().find(|p| v <= p.1).unwrap_or(&parts[parts.len() - 1]);
    let t = ((v - a) / (b - a)).clamp(0.0, 1.0);
    [(low, 1.0 - t), (high, t)].into_iter().filter(|(n, w)| !n.is_empty() && *w > 0.0).collect()
}

impl Macros {
    /// Age in years for the slider (MakeHuman's piecewise-linear map).
    pub fn age_years(&self) -> f64 {
        let a = self.age.clamp(0.0, 1.0);
        if a < 0.1875 {
            1.0 + a / 0.1875 * 10.0
        } else if a < 0.5 {
            11.0 + (a - 0.1875) / 0.3125 * 14.0
        } else {
            25.0 + (a - 0.5) / 0.5 * 65.0
        }
    }

    /// The slider for an age in years (inverse of [`Macros::age_years`]).
    pub fn age_slider(years: f64) -> f64 {
        let y = years.clamp(1.0, 90.0);
        if y < 11.0 {
            (y - 1.0) / 10.0 * 0.1875
        } else if y < 25.0 {
            0.1875 + (y - 11.0) / 14.0 * 0.3125
        } else {
            0.5 + (y - 25.0) / 65.0 * 0.5
        }
    }

    fn genders(&self) -> Vec<(&'static str, f64)> {
        blend(self.gender, &[(0.0, 1.0, "female", "male")])
    }
    fn ages(&self) -> Vec<(&'static str, f64)> {
        blend(self.age, &[(0.0, 0.1875, "baby", "child"), (0.1875, 0.5, "child", "young"), (0.5, 1.0, "young", "old")])
    }
    fn muscles(&self) -> Vec<(&'static str, f64)> {
        blend(self.muscle, &[(0.0, 0.5, "minmuscle", "averagemuscle"), (0.5, 1.0, "averagemuscle", "maxmuscle")])
    }
    fn weights(&self) -> Vec<(&'static str, f64)> {
        blend(self.weight, &[(0.0, 0.5, "minweight", "averageweight"), (0.5, 1.0, "averageweight", "maxweight")])
    }

    /// The macro targets and their weights, as paths below
    /// `targets/macrodetails/` (weights under 1e-9 left out).
    pub fn targets(&self) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        let (gs, ages, ms, ws) = (self.genders(), self.ages(), self.muscles(), self.weights());
        let heights = blend(self.height, &[(0.0, 0.5, "minheight", ""), (0.5, 1.0, "", "maxheight")]);
        let props = blend(self.proportions, &[(0.0, 0.5, "uncommonproportions", ""), (0.5, 1.0, "", "idealproportions")]);
        for &(g, wg) in &gs {
            for &(a, wa) in &ages {
                for (race, wr) in RACES.iter().zip(self.race) {
                    out.push((format!("{race}-{g}-{a}.target.gz"), wr * wg * wa));
                }
                for &(m, wm) in &ms {
                    for &(w, ww) in &ws {
                        let base = wg * wa * wm * ww;
                        out.push((format!("universal-{g}-{a}-{m}-{w}.target.gz"), base));
                        for &(h, wh) in &heights {
                            out.push((format!("height/{g}-{a}-{m}-{w}-{h}.target.gz"), base * wh));
                        }
                        // MakeHuman has no proportions targets for babies.
                        if a != "baby" {
                            for &(p, wp) in &props {
                                out.push((format!("proportions/{g}-{a}-{m}-{w}-{p}.target.gz"), base * wp));
                            }
                        }
                    }
                }
            }
        }
        out.retain(|(_, w)| *w > 1e-9);
        out
    }

    /// The base mesh's `positions` shaped by these sliders, the targets read
    /// from `targets_dir` (the assets' `mpfb2/targets`). A missing or bad
    /// target is a one-line error naming the file.
    pub fn shape(&self, positions: &[[f64; 3]], targets_dir: &Path) -> Result<Vec<[f64; 3]>, String> {
        let mut out = positions.to_vec();
        for (name, w) in self.targets() {
            let path: PathBuf = targets_dir.join("macrodetails").join(&name);
            Target::read(&path, positions.len())?.apply(&mut out, w);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weight_of(t: &[(String, f64)], name: &str) -> f64 {
        t.iter().filter(|(n, _)| n == name).map(|(_, w)| w).sum()
    }

    #[test]
    fn sliders_blend_their_end_targets_as_makehuman() {
        // The default human: the young average body of both sexes, each race a third.
        let t = Macros::default().targets();
        assert!((weight_of(&t, "caucasian-female-young.target.gz") - 0.5 / 3.0).abs() < 1e-12);
        assert!((weight_of(&t, "universal-male-young-averagemuscle-averageweight.target.gz") - 0.5).abs() < 1e-12);
        assert!(t.iter().all(|(n, _)| !n.starts_with("height/") && !n.starts_with("proportions/")), "height and proportions at 0.5 add nothing");
        // By hand: a 43-year-old (age slider 0.5 + 18/65 * 0.5), 70 % male, muscle 0.75, weight 0.2, height 0.9.
        let m = Macros { gender: 0.7, age: Macros::age_slider(43.0), muscle: 0.75, weight: 0.2, height: 0.9, proportions: 0.5, race: [0.0, 0.0, 1.0] };
        assert!((m.age_years() - 43.0).abs() < 1e-9);
        let t = m.targets();
        let old = 18.0 / 65.0;
        let w = 0.7 * (1.0 - old) * 0.5 * 0.4; // male, young, max-/average-muscle 0.5/0.5, averageweight 0.4
        assert!((weight_of(&t, "universal-male-young-maxmuscle-averageweight.target.gz") - w).abs() < 1e-12);
        assert!((weight_of(&t, "universal-female-old-averagemuscle-minweight.target.gz") - 0.3 * old * 0.5 * 0.6).abs() < 1e-12);
        assert!((weight_of(&t, "height/male-young-maxmuscle-averageweight-maxheight.target.gz") - w * 0.8).abs() < 1e-12);
        assert!((weight_of(&t, "caucasian-male-old.target.gz") - 0.7 * old).abs() < 1e-12);
        assert_eq!(weight_of(&t, "african-male-old.target.gz"), 0.0);
        // The universal weights of any body sum to one.
        let sum: f64 = t.iter().filter(|(n, _)| n.starts_with("universal-")).map(|(_, w)| w).sum();
        assert!((sum - 1.0).abs() < 1e-12, "{sum}");
        for (years, slider) in [(1.0, 0.0), (11.0, 0.1875), (25.0, 0.5), (90.0, 1.0)] {
            assert!((Macros::age_slider(years) - slider).abs() < 1e-12);
        }
    }
}
