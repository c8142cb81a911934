//! The report page: sections of figures and tables filled into `reports/report.html`.

use std::fmt::Write;

use arrow::array::Array;
use arrow::datatypes::DataType;
use arrow::util::display::{ArrayFormatter, FormatOptions};

use crate::frame::Frame;

/// The page template (placeholders `{{title}}`, `{{subtitle}}`, `{{toc}}`, `{{sections}}`,
/// `{{footer}}`).
pub const TEMPLATE: &str = include_str!("../../../reports/report.html");

/// Escapes text for HTML.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A query shown under a figure or table: a label (the file, or "inline") and its text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShownSql {
    pub label: String,
    pub sql: String,
}

/// One thing in a section.
#[derive(Debug, Clone, PartialEq)]
pub enum Block {
    Heading(String),
    Figure {
        /// File name of the PNG, relative to the page.
        png: String,
        svg: Option<String>,
        width: u32,
        height: u32,
        alt: String,
        caption: String,
        sql: Vec<ShownSql>,
        /// Shown at half the page width (two per row), e.g. the heatmaps.
        half: bool,
    },
    Table {
        caption: String,
        html: String,
        sql: Vec<ShownSql>,
    },
    Note(String),
}

/// A section of the page.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    pub id: &'static str,
    pub title: &'static str,
    pub intro: String,
    pub blocks: Vec<Block>,
}

fn sql_details(sql: &[ShownSql]) -> String {
    sql.iter().fold(String::new(), |mut s, q| {
        let _ = writeln!(
            s,
            "<details><summary>SQL: {}</summary><pre><code>{}</code></pre></details>",
            escape(&q.label),
            escape(q.sql.trim_end())
        );
        s
    })
}

impl Block {
    fn html(&self) -> String {
        match self {
            Block::Heading(t) => format!("<h3>{}</h3>\n", escape(t)),
            Block::Figure {
                png,
                svg,
                width,
                height,
                alt,
                caption,
                sql,
                half,
            } => {
                let svg_link = svg.as_ref().map_or_else(String::new, |s| {
                    format!(" <a href=\"{}\">SVG</a>", escape(s))
                });
                let class = if *half { " class=\"half\"" } else { "" };
                format!(
                    "<figure{class}>\n<img src=\"{}\" width=\"{width}\" height=\"{height}\" alt=\"{}\">\n<figcaption>{}{svg_link}</figcaption>\n{}</figure>\n",
                    escape(png),
                    escape(alt),
                    escape(caption),
                    sql_details(sql)
                )
            }
            Block::Table { caption, html, sql } => format!(
                "<figure>\n<figcaption>{}</figcaption>\n{html}{}</figure>\n",
                escape(caption),
                sql_details(sql)
            ),
            Block::Note(t) => format!("<p class=\"note\">{}</p>\n", escape(t)),
        }
    }
}

impl Section {
    pub fn html(&self) -> String {
        let mut s = format!(
            "<section id=\"{}\">\n<h2>{}</h2>\n",
            self.id,
            escape(self.title)
        );
        if !self.intro.is_empty() {
            let _ = writeln!(s, "<p>{}</p>", escape(&self.intro));
        }
        for b in &self.blocks {
            s.push_str(&b.html());
        }
        s.push_str("</section>\n");
        s
    }
}

/// The whole page.
pub fn page(title: &str, subtitle: &str, sections: &[Section], footer: &str) -> String {
    let toc: String = sections.iter().fold(String::new(), |mut t, s| {
        let _ = write!(t, "<a href=\"#{}\">{}</a>", s.id, escape(s.title));
        t
    });
    let body: String = sections.iter().map(Section::html).collect();
    TEMPLATE
        .replace("{{title}}", &escape(title))
        .replace("{{subtitle}}", &escape(subtitle))
        .replace("{{toc}}", &toc)
        .replace("{{footer}}", &escape(footer))
        .replace("{{sections}}", &body)
}

/// A query result as an HTML table (floats with 3 decimals), at most `max_rows` rows; the
/// number left out is said under it.
pub fn table(frame: &Frame, max_rows: usize) -> String {
    let Some(first) = frame.batches.first() else {
        return "<p class=\"note\">(no rows)</p>\n".into();
    };
    let schema = first.schema();
    let text_col: Vec<bool> = schema
        .fields()
        .iter()
        .map(|f| {
            matches!(
                f.data_type(),
                DataType::Utf8 | DataType::Utf8View | DataType::LargeUtf8 | DataType::Boolean
            )
        })
        .collect();
    let mut s = String::from("<table>\n<tr>");
    for (f, t) in schema.fields().iter().zip(&text_col) {
        let class = if *t { " class=\"t\"" } else { "" };
        let _ = write!(s, "<th{class}>{}</th>", escape(f.name()));
    }
    s.push_str("</tr>\n");
    let options = FormatOptions::default().with_null("NULL");
    let mut shown = 0;
    'outer: for b in &frame.batches {
        let formatters: Vec<_> = b
            .columns()
            .iter()
            .map(|c| ArrayFormatter::try_new(c.as_ref(), &options).expect("formattable"))
            .collect();
        for r in 0..b.num_rows() {
            if shown == max_rows {
                break 'outer;
            }
            s.push_str("<tr>");
            for (k, c) in b.columns().iter().enumerate() {
                let class = if text_col[k] { " class=\"t\"" } else { "" };
                let cell = if c.is_valid(r)
                    && matches!(c.data_type(), DataType::Float64 | DataType::Float32)
                {
                    let v = arrow::compute::cast(c, &DataType::Float64).expect("float");
                    let v = v
                        .as_any()
                        .downcast_ref::<arrow::array::Float64Array>()
                        .expect("f64")
                        .value(r);
                    format!("{v:.3}")
                } else {
                    formatters[k].value(r).to_string()
                };
                let _ = write!(s, "<td{class}>{}</td>", escape(&cell));
            }
            s.push_str("</tr>\n");
            shown += 1;
        }
    }
    s.push_str("</table>\n");
    let total = frame.len();
    if total > shown {
        let _ = writeln!(
            s,
            "<p class=\"note\">… {} more rows (run the query with <code>grasp sql</code>).</p>",
            total - shown
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_fills_the_template() {
        assert_eq!(escape("a<b & \"c\"'"), "a&lt;b &amp; &quot;c&quot;&#39;");
        let s = Section {
            id: "data",
            title: "Data",
            intro: "x < y".into(),
            blocks: vec![
                Block::Figure {
                    png: "f.png".into(),
                    svg: Some("f.svg".into()),
                    width: 10,
                    height: 20,
                    alt: "alt".into(),
                    caption: "cap".into(),
                    sql: vec![ShownSql {
                        label: "sql/heatmap.sql".into(),
                        sql: "SELECT 1 < 2".into(),
                    }],
                    half: true,
                },
                Block::Note("n".into()),
            ],
        };
        let p = page("T", "sub", &[s], "foot");
        assert!(p.contains("<title>T</title>"));
        assert!(p.contains("<a href=\"#data\">Data</a>"));
        assert!(p.contains(
            "<figure class=\"half\">\n<img src=\"f.png\" width=\"10\" height=\"20\" alt=\"alt\">"
        ));
        assert!(p.contains("<details><summary>SQL: sql/heatmap.sql</summary><pre><code>SELECT 1 &lt; 2</code></pre></details>"));
        assert!(p.contains("<p>x &lt; y</p>"));
        assert!(!p.contains("{{"));
        assert!(!p.contains("http"), "the page must not reach the network");
    }
}
