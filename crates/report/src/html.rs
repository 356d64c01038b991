//! The little HTML the reports need: escaping, and the Markdown tables the
//! commands write (`table2.md`, `metrics.md`, ...) as HTML with captions.
//! Hand-written because the reports' Markdown is only headings, paragraphs
//! and pipe tables: a Markdown crate would bring a general parser for that.

use std::fmt::Write as _;

/// `s` escaped for HTML text and attribute values.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Markdown (headings, paragraphs, pipe tables) as HTML. Headings become
/// `<h3>` (the page has one `<h1>`, its sections `<h2>`); a table takes the
/// heading or paragraph just before it as its `<caption>` (the reports'
/// Markdown puts the unit and what a row is there), so every table says
/// what it is.
pub fn markdown_to_html(md: &str) -> String {
    let mut html = String::new();
    let mut in_table = false;
    // The last heading or paragraph, held back: it becomes the caption of a
    // table that follows it, else it is written as itself.
    let mut pending: Option<(bool, String)> = None;
    let flush = |html: &mut String, pending: &mut Option<(bool, String)>| match pending.take() {
        Some((true, h)) => {
            let _ = writeln!(html, "<h3>{}</h3>", esc(&h));
        }
        Some((false, p)) => {
            let _ = writeln!(html, "<p>{}</p>", esc(&p));
        }
        None => {}
    };
    for line in md.lines() {
        let l = line.trim();
        if l.starts_with('|') {
            if l.contains("---") {
                continue;
            }
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            let tag = if in_table { "td" } else { "th" };
            if !in_table {
                html.push_str("<table>\n");
                if let Some((_, c)) = pending.take() {
                    let _ = writeln!(html, "<caption>{}</caption>", esc(&c));
                }
                in_table = true;
            }
            html.push_str("<tr>");
            for c in cells {
                let _ = write!(html, "<{tag}>{}</{tag}>", esc(c));
            }
            html.push_str("</tr>\n");
            continue;
        }
        if in_table {
            html.push_str("</table>\n");
            in_table = false;
        }
        if l.is_empty() {
            continue;
        }
        flush(&mut html, &mut pending);
        let heading = l.trim_start_matches('#');
        pending = Some(match heading.len() < l.len() {
            true => (true, heading.trim().to_string()),
            false => (false, l.to_string()),
        });
    }
    if in_table {
        html.push_str("</table>\n");
    }
    flush(&mut html, &mut pending);
    html
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_get_the_heading_before_them_as_caption() {
        let h = markdown_to_html("## F1 per pair (%)\n\n| pair | F1 |\n|---|---|\n| 1,2 | 90 <b> |\n\ntext & more\n");
        assert!(h.contains("<caption>F1 per pair (%)</caption>") && !h.contains("<h3>"), "the heading is the caption: {h}");
        assert!(h.contains("<th>pair</th><th>F1</th>") && h.contains("<td>90 &lt;b&gt;</td>"), "{h}");
        assert!(h.contains("<p>text &amp; more</p>") && !h.contains("<h1>"), "{h}");
        let h = markdown_to_html("# A\n\nSome words.\n\n| a |\n|---|\n| 1 |\n## B\n");
        assert!(h.contains("<h3>A</h3>") && h.contains("<caption>Some words.</caption>") && h.ends_with("<h3>B</h3>\n"), "{h}");
    }
}
