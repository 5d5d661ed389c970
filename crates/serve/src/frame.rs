//! What the pages draw: the simulator's display list ([`nearmiss_sim::render::display_list`],
//! exactly what the PNG and GIF renderers rasterise) as compact JSON for a canvas, split into
//! the scene (paintings and buildings, sent once) and the movers (sent every step), plus the
//! camera images as binary WebSocket messages.
//!
//! A shape is an array: `["q", colour, x0, y0, … x3, y3]` (a quadrilateral), `["c", colour,
//! cx, cy, r]` (a disc) or `["r", colour, cx, cy, inner, outer]` (a ring, filled even-odd),
//! in pixels of an image `width × height` with the origin top-left; colours are `#rrggbb`.

use nearmiss_camera::{Image, ImageKind};
use nearmiss_scenarios::Env;
use nearmiss_sim::render::{display_list, Item, Prim, RenderOptions};
use nearmiss_sim::World;
use serde::Serialize;
use serde_json::{json, Value};

/// The widest top view sent, pixels (the page scales it to the window).
const MAX_WIDTH_PX: f64 = 960.0;

/// The scale of a world's top view: CARLO's 8 px/m, less for worlds wider than
/// [`MAX_WIDTH_PX`].
pub fn options_for(world: &World) -> RenderOptions {
    let fit = MAX_WIDTH_PX / world.width.max(1e-9);
    RenderOptions {
        pixels_per_metre: 8.0_f64.min(fit).max(1e-3),
        ..RenderOptions::default()
    }
}

/// The still part of a top view.
#[derive(Clone, Debug, Serialize)]
pub struct Scene {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Pixels per metre.
    pub ppm: f64,
    /// The road colour.
    pub background: String,
    /// Paintings and buildings, back to front.
    pub items: Vec<Value>,
}

fn is_still(item: &Item) -> bool {
    matches!(
        item.class,
        "painting" | "rectangle-building" | "circle-building" | "ring-building"
    )
}

/// One decimal of a pixel is finer than the screen shows, and keeps frames small.
fn px(v: f64) -> Value {
    json!((v * 10.0).round() / 10.0)
}

fn shape(item: &Item) -> Value {
    let c = item.color.hex();
    match item.prim {
        Prim::Quad(k) => {
            let mut v = vec![json!("q"), json!(c)];
            for (x, y) in k {
                v.push(px(x));
                v.push(px(y));
            }
            Value::Array(v)
        }
        Prim::Circle { center, radius } => {
            json!(["c", c, px(center.0), px(center.1), px(radius)])
        }
        Prim::Ring {
            center,
            inner,
            outer,
        } => json!(["r", c, px(center.0), px(center.1), px(inner), px(outer)]),
    }
}

/// The scene of `world` (its still shapes) and, separately, its movers' shapes.
pub fn split(world: &World, opts: &RenderOptions) -> (Scene, Vec<Value>) {
    // The options are built by `options_for`, whose scale fits any finite world; a world that
    // still cannot be drawn (not finite) is sent empty rather than failing the session.
    let (width, height, items) = display_list(world, opts).unwrap_or((0, 0, Vec::new()));
    let (still, moving): (Vec<&Item>, Vec<&Item>) = items.iter().partition(|i| is_still(i));
    let scene = Scene {
        width,
        height,
        ppm: opts.pixels_per_metre,
        background: opts.background.hex(),
        items: still.into_iter().map(shape).collect(),
    };
    (scene, moving.into_iter().map(shape).collect())
}

/// The movers of `world`.
pub fn movers(world: &World, opts: &RenderOptions) -> Vec<Value> {
    split(world, opts).1
}

/// The ego's true state.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Ego {
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Heading, radians.
    pub heading: f64,
    /// Speed, m/s.
    pub speed: f64,
}

/// One step of an episode as a page shows it.
#[derive(Clone, Debug, Serialize)]
pub struct Frame {
    /// Steps taken so far (0 at reset).
    pub step: u32,
    /// Simulated time, seconds.
    pub t: f64,
    /// The movers' shapes.
    pub movers: Vec<Value>,
    /// The ego.
    pub ego: Ego,
    /// The observation after the step, in the scenario's component order.
    pub observation: Vec<f32>,
    /// The action that led here (steer, accel), none at reset.
    pub action: Option<[f64; 2]>,
    /// The mode in force for that action (index into the modes), if known.
    pub mode: Option<usize>,
    /// The step's reward.
    pub reward: f64,
    /// Whether the watched ado car was visible to the ego.
    pub ado_visible: bool,
    /// The ego collided in this step.
    pub collision: bool,
    /// It reached its destination.
    pub destination: bool,
    /// The episode has ended.
    pub done: bool,
}

/// The frame of `env`'s current state.
pub fn frame_of(
    env: &Env,
    opts: &RenderOptions,
    step: u32,
    reward: f64,
    mode: Option<usize>,
    acted: bool,
) -> Frame {
    let i = env.info();
    Frame {
        step,
        t: i.t,
        movers: movers(env.world(), opts),
        ego: Ego {
            x: i.ego.x,
            y: i.ego.y,
            heading: i.ego.heading,
            speed: i.ego.speed,
        },
        observation: env.observation().values.clone(),
        action: acted.then_some([i.applied.steering, i.applied.acceleration]),
        mode,
        reward,
        ado_visible: i.ado_visible,
        collision: i.collision,
        destination: i.destination,
        done: env.is_done(),
    }
}

/// A camera image as a binary message: a 6-byte header (camera index, 0 grey or 1 RGB, width
/// and height as little-endian u16) and the pixels, row-major, 1 or 3 bytes each (depth mapped
/// to grey, near bright, 50 m and beyond black).
pub fn image_message(index: usize, image: &Image) -> Vec<u8> {
    let (w, h) = (
        image.width.min(65535) as u16,
        image.height.min(65535) as u16,
    );
    let rgb = image.kind == ImageKind::Rgb;
    let mut out = Vec::with_capacity(6 + image.data.len());
    out.push(index.min(255) as u8);
    out.push(u8::from(rgb));
    out.extend_from_slice(&w.to_le_bytes());
    out.extend_from_slice(&h.to_le_bytes());
    match image.kind {
        ImageKind::Rgb | ImageKind::Detection => out.extend_from_slice(&image.data),
        ImageKind::Depth => out.extend(image.data.chunks_exact(4).map(|b| {
            let d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            (255.0 * (1.0 - (d / 50.0).clamp(0.0, 1.0))) as u8
        })),
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nearmiss_scenarios::{Scenario, SettingChoice};
    use std::sync::Arc;

    /// The scene and the movers together are the whole display list, in its order.
    #[test]
    fn the_scene_and_the_movers_make_the_whole_picture() {
        let s = Arc::new(Scenario::builtin("merge").unwrap().unwrap());
        let mut env = Env::new(s, SettingChoice::Mixed);
        env.reset_episode(3, 0);
        let opts = options_for(env.world());
        let (scene, movers) = split(env.world(), &opts);
        let (w, h, all) = display_list(env.world(), &opts).unwrap();
        assert_eq!((scene.width, scene.height), (w, h));
        assert_eq!(scene.items.len() + movers.len(), all.len());
        assert!(movers.len() >= 2, "the ego and the other cars move");
        assert!(scene.width as f64 <= MAX_WIDTH_PX + 1.0);
        let q = movers.iter().find(|m| m[0] == "q").unwrap();
        assert_eq!(q.as_array().unwrap().len(), 10, "a quad has 4 corners");
    }

    #[test]
    fn images_carry_their_shape_in_the_header() {
        let mut im = Image::new(ImageKind::Rgb, 4, 2);
        im.data[0] = 9;
        let m = image_message(1, &im);
        assert_eq!(&m[..6], &[1, 1, 4, 0, 2, 0]);
        assert_eq!(m.len(), 6 + 4 * 2 * 3);
        assert_eq!(m[6], 9);
        let d = Image::new(ImageKind::Depth, 3, 1);
        assert_eq!(image_message(0, &d).len(), 6 + 3, "depth is sent as grey");
    }
}
