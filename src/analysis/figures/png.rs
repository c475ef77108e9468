//! PNG figures: the SVG rasterised by resvg with the system's fonts.

use super::figure_err;
use crate::analysis::error::AnalysisError;

/// The families tried, in order, for the figures' sans-serif text.
const SANS_FAMILIES: [&str; 4] = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"];

/// Rasterises SVG figures with the system's fonts (loaded once per renderer).
#[derive(Debug)]
pub struct PngRenderer {
    options: resvg::usvg::Options<'static>,
}

impl PngRenderer {
    /// Loads the system fonts; fails when there is none to draw text with.
    pub fn new() -> Result<Self, AnalysisError> {
        let mut options = resvg::usvg::Options::default();
        let db = options.fontdb_mut();
        db.load_system_fonts();
        let families: Vec<String> = db
            .faces()
            .flat_map(|f| f.families.iter().map(|(name, _)| name.clone()))
            .collect();
        let family = SANS_FAMILIES
            .iter()
            .find(|want| families.iter().any(|f| f == *want))
            .map(|f| f.to_string())
            .or_else(|| families.first().cloned())
            .ok_or_else(|| {
                figure_err(
                    "png",
                    "no system font found to draw the text of the PNG figures; install one \
                     (Debian: apt-get install fonts-dejavu-core) or use the SVG figures",
                )
            })?;
        db.set_sans_serif_family(family.clone());
        options.font_family = family;
        Ok(PngRenderer { options })
    }

    /// The PNG of an SVG document.
    pub fn render(&self, name: &str, svg: &str) -> Result<Vec<u8>, AnalysisError> {
        let tree =
            resvg::usvg::Tree::from_str(svg, &self.options).map_err(|e| figure_err(name, e))?;
        let size = tree.size().to_int_size();
        let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
            .ok_or_else(|| figure_err(name, "empty figure"))?;
        pixmap.fill(resvg::tiny_skia::Color::WHITE);
        resvg::render(
            &tree,
            resvg::tiny_skia::Transform::identity(),
            &mut pixmap.as_mut(),
        );
        pixmap.encode_png().map_err(|e| figure_err(name, e))
    }
}
