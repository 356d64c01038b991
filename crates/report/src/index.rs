//! The demo's `index.html`: one title, a summary first (what ran, the
//! headline numbers in one short table, what they say, links to every
//! section), then the sections, each table with a caption saying what a row
//! is and the unit, each figure with a caption.

use crate::html::{esc, markdown_to_html};
use std::fmt::Write as _;

/// One paper pair's headline: F1 in [0, 1].
#[derive(Clone, Debug)]
pub struct PairHeadline {
    /// `1,4` (1-based cameras).
    pub pair: String,
    /// The paper's best F1 on real WILDTRACK (Table 2, as a fraction), when the pair is the paper's.
    pub paper: Option<f64>,
    /// Ours, best of the paper's 48 configurations (M4/M5), and which.
    pub best_of_48: f64,
    pub best_of_48_config: String,
    /// The best method at the default configuration, and its name.
    pub best_method: f64,
    pub best_method_name: String,
    /// The homography-only baseline (geometric) at the default configuration.
    pub geometric: f64,
}

/// The all-camera headline.
#[derive(Clone, Debug)]
pub struct AllCameraHeadline {
    pub method: String,
    pub pairs: usize,
    pub pooled_f1: f64,
    pub ipaa_100: f64,
    pub idf1: f64,
    pub id_switches: u64,
    /// Each pair solved alone (the pairwise baseline).
    pub pairwise_f1: f64,
    pub pairwise_ipaa_100: f64,
}

/// One section of the page.
#[derive(Clone, Debug)]
pub struct Section {
    /// The anchor (`table2`).
    pub id: String,
    pub title: String,
    /// What the section shows: what a table's row is, the units.
    pub intro: String,
    /// Markdown (headings, paragraphs, pipe tables) of the command's own file.
    pub markdown: String,
    /// Figures: (path relative to the page, caption).
    pub figures: Vec<(String, String)>,
    /// Extra HTML after the figures (links).
    pub html: String,
}

/// Everything the page shows.
#[derive(Clone, Debug)]
pub struct IndexPage {
    pub title: String,
    /// Sentences on what ran.
    pub what_ran: Vec<String>,
    pub pairs: Vec<PairHeadline>,
    pub all_cameras: Option<AllCameraHeadline>,
    /// Notes on degenerate figures and missing steps.
    pub notes: Vec<String>,
    pub sections: Vec<Section>,
}

fn pct(v: f64) -> String {
    format!("{:.2}", 100.0 * v)
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

impl IndexPage {
    /// Two or three sentences on what the headline numbers say.
    pub fn reading(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let (Some(best), Some(geo)) = (mean(self.pairs.iter().map(|p| p.best_method)), mean(self.pairs.iter().map(|p| p.geometric))) {
            let worst = self.pairs.iter().min_by(|a, b| a.best_method.total_cmp(&b.best_method)).expect("pairs");
            let mut s = format!(
                "Over the {} camera pairs, the best method at the default configuration averages {} % F1 (worst pair {}: {} %, {}), against {} % for the homography alone (geometric)",
                self.pairs.len(),
                pct(best),
                worst.pair,
                pct(worst.best_method),
                worst.best_method_name,
                pct(geo)
            );
            match mean(self.pairs.iter().filter_map(|p| p.paper)) {
                Some(paper) => {
                    let _ = write!(s, "; the paper reports {} % on average for LoFTR with M4/M5 on real WILDTRACK, a different scene, so the two are not directly comparable.", pct(paper));
                }
                None => s.push('.'),
            }
            out.push(s);
            let m48 = mean(self.pairs.iter().map(|p| p.best_of_48)).expect("pairs");
            out.push(format!(
                "The paper's own protocol (M4/M5, best of its 48 configurations per pair, Table 2) gives {} % on average here: {}.",
                pct(m48),
                if m48 + 1e-9 >= best { "the paper's metrics are as good as the other methods on this scene" } else { "the methods beyond the paper (geometric refinement, fused) do better than the paper's metrics on this scene" }
            ));
        }
        if let Some(a) = &self.all_cameras {
            out.push(format!(
                "All cameras at once ({}, {} pairs): pooled F1 {} % and IPAA-100 {} % (every view of a person right), against {} % and {} % with each pair solved alone; over time, IDF1 {} % with {} ID switches.",
                a.method,
                a.pairs,
                pct(a.pooled_f1),
                pct(a.ipaa_100),
                pct(a.pairwise_f1),
                pct(a.pairwise_ipaa_100),
                pct(a.idf1),
                a.id_switches
            ));
        }
        out
    }

    /// The page.
    pub fn html(&self) -> String {
        let mut h = String::from("<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n");
        let _ = writeln!(h, "<title>{}</title>", esc(&self.title));
        h.push_str(STYLE);
        h.push_str("</head><body>\n");
        let _ = writeln!(h, "<h1>{}</h1>", esc(&self.title));
        h.push_str("<nav><a href=\"#summary\">Summary</a>");
        for s in &self.sections {
            let _ = write!(h, " · <a href=\"#{}\">{}</a>", esc(&s.id), esc(&s.title));
        }
        h.push_str("</nav>\n<section id=\"summary\"><h2>Summary</h2>\n");
        for s in &self.what_ran {
            let _ = writeln!(h, "<p>{}</p>", esc(s));
        }
        if !self.pairs.is_empty() {
            h.push_str("<table class=\"headline\"><caption>F1 % per camera pair (cameras 1-based; one row per pair): the paper's best on real WILDTRACK, ours with the paper's protocol, the best of all our methods at the default configuration, and the homography-only baseline.</caption>\n");
            h.push_str("<tr><th>pair</th><th>paper, best (LoFTR, Table 2)</th><th>ours, best of 48 (M4/M5)</th><th>ours, best method</th><th>geometric (baseline)</th></tr>\n");
            for p in &self.pairs {
                let _ = writeln!(
                    h,
                    "<tr><td>{}</td><td>{}</td><td>{} <small>({})</small></td><td>{} <small>({})</small></td><td>{}</td></tr>",
                    esc(&p.pair),
                    p.paper.map_or("-".into(), pct),
                    pct(p.best_of_48),
                    esc(&p.best_of_48_config),
                    pct(p.best_method),
                    esc(&p.best_method_name),
                    pct(p.geometric)
                );
            }
            h.push_str("</table>\n");
        }
        if let Some(a) = &self.all_cameras {
            let _ = writeln!(
                h,
                "<table class=\"headline\"><caption>All cameras at once, one row per way of solving (values in %, ID switches a count).</caption>\n<tr><th></th><th>pooled F1</th><th>IPAA-100</th><th>IDF1</th><th>ID switches</th></tr>\n<tr><td>all cameras ({})</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n<tr><td>each pair alone (pairwise baseline)</td><td>{}</td><td>{}</td><td>-</td><td>-</td></tr>\n</table>",
                esc(&a.method),
                pct(a.pooled_f1),
                pct(a.ipaa_100),
                pct(a.idf1),
                a.id_switches,
                pct(a.pairwise_f1),
                pct(a.pairwise_ipaa_100)
            );
        }
        for s in self.reading() {
            let _ = writeln!(h, "<p class=\"reading\">{}</p>", esc(&s));
        }
        for n in &self.notes {
            let _ = writeln!(h, "<p class=\"note\">Note: {}</p>", esc(n));
        }
        h.push_str("</section>\n");
        for s in &self.sections {
            let _ = writeln!(h, "<section id=\"{}\"><h2>{}</h2>", esc(&s.id), esc(&s.title));
            if !s.intro.is_empty() {
                let _ = writeln!(h, "<p class=\"intro\">{}</p>", esc(&s.intro));
            }
            h.push_str(&markdown_to_html(&s.markdown));
            if !s.figures.is_empty() {
                h.push_str("<div class=\"grid\">\n");
                for (src, cap) in &s.figures {
                    let _ = writeln!(h, "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>", esc(src), esc(cap), esc(cap));
                }
                h.push_str("</div>\n");
            }
            h.push_str(&s.html);
            h.push_str("</section>\n");
        }
        h.push_str("</body></html>\n");
        h
    }
}

const STYLE: &str = "<style>body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}nav{margin:0.5em 0 1em;line-height:1.8}\
table{border-collapse:collapse;margin:1em 0}caption{caption-side:top;text-align:left;font-style:italic;padding:0.3em 0;color:#444}\
td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}th{background:#eee}td:first-child{text-align:left}\
img{max-width:100%}figure{margin:0.5em 0}figcaption{font-size:0.9em;color:#444}.grid{display:grid;grid-template-columns:1fr 1fr;gap:8px}\
.intro{color:#333;max-width:60em}.reading{max-width:60em}.note{color:#8a4b00;max-width:60em}section{margin-top:2em}</style>\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_title_a_summary_and_a_caption_for_every_table() {
        let page = IndexPage {
            title: "mvassoc report".into(),
            what_ran: vec!["Ran it.".into()],
            pairs: vec![PairHeadline {
                pair: "1,4".into(),
                paper: Some(0.96),
                best_of_48: 0.9,
                best_of_48_config: "M5, theta 0".into(),
                best_method: 0.95,
                best_method_name: "fused".into(),
                geometric: 0.93,
            }],
            all_cameras: None,
            notes: vec!["degenerate".into()],
            sections: vec![Section {
                id: "methods".into(),
                title: "Methods".into(),
                intro: "Rows: pairs; F1 %.".into(),
                markdown: "## Methods: F1 %\n\n| pair | F1 |\n|---|---|\n| 1,4 | 90 |\n".into(),
                figures: vec![("a.png".into(), "A figure".into())],
                html: String::new(),
            }],
        };
        let h = page.html();
        assert_eq!(h.matches("<h1>").count(), 1);
        assert_eq!(h.matches("<table").count(), h.matches("<caption>").count(), "{h}");
        assert!(h.contains("href=\"#methods\"") && h.contains("id=\"methods\""));
        assert!(h.contains("averages 95.00 % F1") && h.contains("93.00 % for the homography alone"), "{h}");
        assert!(h.contains("<figcaption>A figure</figcaption>") && h.contains("Note: degenerate"));
    }
}
