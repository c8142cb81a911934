//! The report under construction: the SQL session over the inputs' tables, the figures written
//! so far, and what every section draws with (queries, charts, image grids, the page).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use datafusion::prelude::SessionContext;
use grasp_engine::StageError;
use grasp_eval::queries::Query;
use serde::Serialize;

use crate::frame::Frame;
use crate::html::{self, Block, Section, ShownSql};
use crate::plot::{self, Figure, ImageGrid};
use crate::stage::ReportParams;

/// One written figure, for `report/figures.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FigureEntry {
    pub section: &'static str,
    pub kind: &'static str,
    pub title: String,
    pub png: String,
    pub svg: Option<String>,
    pub sql: Vec<String>,
}

/// The page being built: its sections fill it in order (`crate::sections`).
pub(crate) struct Report {
    pub(crate) ctx: SessionContext,
    /// The tables the inputs have.
    pub(crate) tables: BTreeSet<String>,
    pub(crate) params: ReportParams,
    /// The `report/` folder.
    pub(crate) dir: PathBuf,
    pub(crate) figures: Vec<FigureEntry>,
}

pub(crate) fn err(e: impl std::error::Error + Send + Sync + 'static) -> StageError {
    StageError::Other(Box::new(e))
}

/// A query file shown as it is.
pub(crate) fn shown(q: &Query) -> ShownSql {
    ShownSql {
        label: q.file.to_owned(),
        sql: q.sql.to_owned(),
    }
}

/// A query file shown as the report ran it: wrapped in a filter (`crate::queries`).
pub(crate) fn shown_as_run(q: &Query, sql: &str) -> ShownSql {
    ShownSql {
        label: q.file.to_owned(),
        sql: sql.to_owned(),
    }
}

impl Report {
    /// Whether the inputs have every table `q` reads.
    pub(crate) fn has(&self, q: &Query) -> bool {
        q.tables.iter().all(|t| self.tables.contains(*t))
    }

    pub(crate) async fn query(&self, sql: &str) -> Result<Frame, StageError> {
        grasp_eval::sql::run_query(&self.ctx, sql)
            .await
            .map(Frame::new)
            .map_err(err)
    }

    fn stem(&self, kind: &str) -> String {
        format!("fig-{:02}-{kind}", self.figures.len() + 1)
    }

    /// Renders a chart (PNG and, with `svg`, SVG) and returns its block.
    pub(crate) fn chart(
        &mut self,
        section: &'static str,
        kind: &'static str,
        fig: &impl Figure,
        title: &str,
        caption: String,
        sql: Vec<ShownSql>,
    ) -> Result<Block, StageError> {
        let stem = self.stem(kind);
        let w = plot::render(fig, &self.dir, &stem, self.params.svg).map_err(err)?;
        let (width, height) = fig.size();
        Ok(self.entry(
            section,
            kind,
            title,
            &w.png,
            w.svg.as_deref(),
            (width, height),
            caption,
            sql,
        ))
    }

    /// Writes an image grid (PNG only) and returns its block.
    pub(crate) fn grid(
        &mut self,
        section: &'static str,
        kind: &'static str,
        grid: &ImageGrid,
        caption: String,
        sql: Vec<ShownSql>,
    ) -> Result<Block, StageError> {
        let stem = self.stem(kind);
        let png = self.dir.join(format!("{stem}.png"));
        let size = grid.write_png(&png).map_err(err)?;
        Ok(self.entry(
            section,
            kind,
            &grid.title.clone(),
            &png,
            None,
            size,
            caption,
            sql,
        ))
    }

    fn entry(
        &mut self,
        section: &'static str,
        kind: &'static str,
        title: &str,
        png: &Path,
        svg: Option<&Path>,
        (width, height): (u32, u32),
        caption: String,
        sql: Vec<ShownSql>,
    ) -> Block {
        let name = |p: &Path| p.file_name().expect("file").to_string_lossy().into_owned();
        self.figures.push(FigureEntry {
            section,
            kind,
            title: title.to_owned(),
            png: name(png),
            svg: svg.map(name),
            sql: sql.iter().map(|s| s.label.clone()).collect(),
        });
        Block::Figure {
            png: name(png),
            svg: svg.map(name),
            width,
            height,
            alt: title.to_owned(),
            caption,
            sql,
            half: matches!(kind, "heatmap" | "violin"),
        }
    }

    /// Writes `index` (the page of `sections`) and `figures.json` beside it.
    pub(crate) fn write(
        &self,
        index: &Path,
        subtitle: &str,
        sections: &[Section],
    ) -> Result<(), StageError> {
        let footer = "Made by grasp's report stage. Every figure shows the SQL that made it; \
                      run it yourself with `grasp sql --file sql/<name>.sql`.";
        let page = html::page(&self.params.title, subtitle, sections, footer);
        grasp_io::write_atomic(index, page.as_bytes())?;
        let json = serde_json::to_string_pretty(&self.figures).expect("figures serialise");
        grasp_io::write_atomic(&self.dir.join("figures.json"), json.as_bytes())?;
        Ok(())
    }
}
