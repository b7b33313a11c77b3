//! `--plot FILE.png|svg`: the figures a person would rather look at than read. A swarm run gives
//! the XY trajectories of leader and followers against their anchors, the tracking error over time
//! and the speeds over time (as the paper's figures); a walk gives the foot trajectories and the
//! body path. Text uses an embedded DejaVu Sans (pure-Rust ab_glyph), so no system fonts are needed.

mod draw;

pub(crate) use draw::colour;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use swarmgear_model::swarm::SwarmRun;
use swarmgear_model::walker::{WalkResult, WalkerConfig};

/// The font family every plot uses (registered once from the embedded TTF).
pub const FONT: &str = "sans-serif";

static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The file name has no `.png` or `.svg` extension.
    #[error("plot file {path}: the name must end in .png or .svg")]
    Format {
        /// The file.
        path: PathBuf,
    },
    /// Nothing to draw.
    #[error("plot {path}: {what} is empty")]
    Empty {
        /// The file.
        path: PathBuf,
        /// What was empty.
        what: &'static str,
    },
    /// plotters failed (usually writing the file).
    #[error("plot {path}: {message}")]
    Draw {
        /// The file.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
}

/// The image format, from the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Raster PNG.
    Png,
    /// Vector SVG.
    Svg,
}

impl Format {
    /// The format of `path` by its extension (case-insensitive).
    pub fn of(path: &Path) -> Result<Self, PlotError> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("png") => Ok(Self::Png),
            Some("svg") => Ok(Self::Svg),
            _ => Err(PlotError::Format { path: path.to_owned() }),
        }
    }
}

/// Draw a swarm run: XY trajectories against anchors, error over time, speeds over time.
pub fn swarm(path: &Path, run: &SwarmRun, title: &str) -> Result<(), PlotError> {
    if run.times.len() < 2 || run.positions.is_empty() {
        return Err(PlotError::Empty { path: path.to_owned(), what: "the swarm run" });
    }
    render(path, (1500, 520), &Figure::Swarm { run, title })
}

/// Draw a walk: each foot's trajectory in the body frame (side view) and the body's path.
pub fn walk(path: &Path, walk: &WalkResult, cfg: &WalkerConfig, title: &str) -> Result<(), PlotError> {
    if walk.body.len() < 2 {
        return Err(PlotError::Empty { path: path.to_owned(), what: "the walk" });
    }
    render(path, (1200, 680), &Figure::Walk { walk, cfg, title })
}

/// What to draw.
pub(crate) enum Figure<'a> {
    Swarm { run: &'a SwarmRun, title: &'a str },
    Walk { walk: &'a WalkResult, cfg: &'a WalkerConfig, title: &'a str },
}

/// Registers the embedded font once (plotters' registry is global); every plot calls it first.
pub(crate) fn register_font() {
    static DONE: OnceLock<bool> = OnceLock::new();
    DONE.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok());
}

/// Something that draws itself onto any plotters backend (the one home of the PNG/SVG choice).
pub(crate) trait Drawing {
    /// Draws onto `root` (already sized); errors as text.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

impl Drawing for Figure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        draw::figure(root, self)
    }
}

/// Draws `drawing` into `path` at `size` pixels, PNG or SVG by the extension, with the embedded
/// font registered.
pub(crate) fn render(path: &Path, size: (u32, u32), drawing: &impl Drawing) -> Result<(), PlotError> {
    let format = Format::of(path)?;
    register_font();
    let draw_err = |message: String| PlotError::Draw { path: path.to_owned(), message };
    match format {
        Format::Png => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            drawing.draw(&root).map_err(draw_err)?;
            root.present().map_err(|e| draw_err(e.to_string()))
        }
        Format::Svg => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            drawing.draw(&root).map_err(draw_err)?;
            root.present().map_err(|e| draw_err(e.to_string()))
        }
    }
}
