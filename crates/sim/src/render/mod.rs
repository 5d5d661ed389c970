//! Rendering: top-down pictures of a [`World`](crate::World) as PNG, SVG or animated GIF.
//!
//! The picture shows the whole world rectangle with the origin at the lower-left corner and
//! +y pointing up, as CARLO's visualiser does: a point (x, y) metres lands on pixel column
//! `x · ppm` and row `(world.height − y) · ppm`. Entities are drawn in CARLO's order —
//! paintings, then buildings (every other static entity), then movable entities, each group
//! in the order the entities were added — filled with their [`Entity::color`]. Cars and trucks
//! get a darker windshield stripe near their front edge so that their heading is visible.
//!
//! All three outputs are built from the same display list, so the SVG shows exactly what
//! the PNG shows.
//!
//! ```
//! use nearmiss_sim::render::{render_png, RenderOptions};
//! use nearmiss_sim::{Entity, Point, World};
//! let mut world = World::new(0.1, 40.0, 30.0);
//! world.add(Entity::car(Point::new(20.0, 10.0), 0.0));
//! let png = render_png(&world, &RenderOptions::default()).unwrap();
//! assert_eq!(&png[1..4], b"PNG");
//! ```
//!
//! [`Entity::color`]: crate::Entity::color

mod animation;
mod raster;
mod scene;
mod svg;

pub use animation::GifRecorder;
pub use raster::{render_pixmap, render_png};
pub use scene::{Item, Prim};
pub use svg::render_svg;

/// The display list every output draws, for drawing elsewhere (a web page's canvas): the image
/// size in pixels and every filled shape, back to front, in pixel coordinates — exactly what
/// [`render_png`] rasterises.
///
/// # Errors
/// As [`render_pixmap`]: an invalid scale or world size, or an image too large.
pub fn display_list(
    world: &World,
    opts: &RenderOptions,
) -> Result<(u32, u32, Vec<Item>), RenderError> {
    let view = scene::View::checked(world, opts)?;
    Ok((
        view.width_px,
        view.height_px,
        scene::display_list(world, &view),
    ))
}

use crate::color::Color;
use crate::world::World;

/// The largest image side [`render_pixmap`] accepts, pixels.
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// How to draw a world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Scale, pixels per metre (CARLO's `ppm`); must be positive and finite.
    pub pixels_per_metre: f64,
    /// Colour of the road surface, i.e. everywhere no entity is drawn.
    pub background: Color,
    /// Smooth (anti-aliased) edges. Off gives hard edges and only the entities' exact colours.
    pub antialias: bool,
}

impl Default for RenderOptions {
    /// 8 px/m (CARLO's default), [`Color::ROAD`] background, anti-aliased.
    fn default() -> Self {
        Self {
            pixels_per_metre: 8.0,
            background: Color::ROAD,
            antialias: true,
        }
    }
}

/// Why a picture could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The scale is zero, negative or not finite.
    #[error("pixels per metre must be a positive finite number, got {0}")]
    InvalidScale(f64),
    /// The world has no area or a non-finite side.
    #[error(
        "cannot render a world of {width} m × {height} m: both sides must be positive and finite"
    )]
    InvalidWorldSize {
        /// World width, metres.
        width: f64,
        /// World height, metres.
        height: f64,
    },
    /// The image would exceed [`MAX_IMAGE_SIDE`] pixels on a side.
    #[error(
        "the image would be {width_px:.0} × {height_px:.0} px, more than {MAX_IMAGE_SIDE} px \
         on a side; lower the pixels per metre"
    )]
    ImageTooLarge {
        /// Requested width, pixels.
        width_px: f64,
        /// Requested height, pixels.
        height_px: f64,
    },
    /// PNG encoding failed.
    #[error("could not encode the PNG: {0}")]
    Png(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// GIF encoding failed.
    #[error("could not encode the GIF: {0}")]
    Gif(#[from] ::gif::EncodingError),
    /// A GIF frame differs in size from the first one (the world was resized in between).
    #[error(
        "all GIF frames must have the same size: the first is {first_width} × {first_height} px, \
         this one {width} × {height} px"
    )]
    FrameSizeChanged {
        /// Width of the first frame, pixels.
        first_width: u32,
        /// Height of the first frame, pixels.
        first_height: u32,
        /// Width of the rejected frame, pixels.
        width: u32,
        /// Height of the rejected frame, pixels.
        height: u32,
    },
    /// [`GifRecorder::finish`] was called before any frame was pushed.
    #[error("the GIF has no frames: push at least one world before finishing")]
    NoFrames,
}

impl RenderError {
    /// Whether the caller's input caused the error (exit 2): a scale, a world or frames that
    /// cannot be drawn. Encoder failures and finishing an empty GIF are ours (exit 1).
    pub fn is_user_error(&self) -> bool {
        match self {
            RenderError::InvalidScale(_)
            | RenderError::InvalidWorldSize { .. }
            | RenderError::ImageTooLarge { .. }
            | RenderError::FrameSizeChanged { .. } => true,
            RenderError::Png(_) | RenderError::Gif(_) | RenderError::NoFrames => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_send_sync_and_readable() {
        fn assert_send_sync<T: Send + Sync + std::error::Error>() {}
        assert_send_sync::<RenderError>();
        let e = RenderError::ImageTooLarge {
            width_px: 80000.0,
            height_px: 12.0,
        };
        let msg = e.to_string();
        assert!(msg.contains("80000 × 12 px"), "{msg}");
        assert!(msg.contains("16384"), "{msg}");
    }

    #[test]
    fn default_options_match_carlo() {
        let o = RenderOptions::default();
        assert_eq!(o.pixels_per_metre, 8.0);
        assert_eq!(o.background, Color::ROAD);
        assert!(o.antialias);
    }
}
