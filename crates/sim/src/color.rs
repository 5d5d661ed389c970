//! Colours for rendering, with CARLO's defaults.

use std::fmt;
use std::str::FromStr;

/// An sRGB colour with alpha.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Color {
    /// Red, 0–255.
    pub r: u8,
    /// Green, 0–255.
    pub g: u8,
    /// Blue, 0–255.
    pub b: u8,
    /// Opacity, 0–255.
    pub a: u8,
}

impl Color {
    /// An opaque colour.
    pub const fn rgb(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b, a: 255 }
    }
    /// The ego car (CARLO's default car colour, Tk "red").
    pub const EGO: Color = Color::rgb(0xff, 0x00, 0x00);
    /// Other cars (Tk "blue").
    pub const ADO: Color = Color::rgb(0x00, 0x00, 0xff);
    /// Trucks: a darker blue, so that an occluding truck stands out from the ado car.
    pub const TRUCK: Color = Color::rgb(0x1e, 0x3a, 0x8a);
    /// Pedestrians (Tk "LightSalmon3").
    pub const PEDESTRIAN: Color = Color::rgb(0xcd, 0x81, 0x62);
    /// Buildings (Tk "gray26").
    pub const BUILDING: Color = Color::rgb(0x42, 0x42, 0x42);
    /// Road surface, the window background (Tk "gray").
    pub const ROAD: Color = Color::rgb(0xbe, 0xbe, 0xbe);
    /// Sidewalks and crossings (Tk "gray80").
    pub const SIDEWALK: Color = Color::rgb(0xcc, 0xcc, 0xcc);
    /// Lane markings.
    pub const WHITE: Color = Color::rgb(0xff, 0xff, 0xff);

    /// `#rrggbb` notation.
    pub fn hex(&self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.r, self.g, self.b)
    }
}

impl fmt::Display for Color {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.hex())
    }
}

/// Error for a colour that is neither `#rrggbb` nor a known name.
#[derive(Debug, thiserror::Error)]
#[error("unknown colour {0:?}: expected #rrggbb or one of red, blue, truck, pedestrian, building, road, sidewalk, white, gray26, gray80, gray")]
pub struct ParseColorError(String);

impl FromStr for Color {
    type Err = ParseColorError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let named = match s.to_ascii_lowercase().as_str() {
            "red" | "ego" => Some(Color::EGO),
            "blue" | "ado" => Some(Color::ADO),
            "truck" => Some(Color::TRUCK),
            "pedestrian" | "lightsalmon3" => Some(Color::PEDESTRIAN),
            "building" | "gray26" | "grey26" => Some(Color::BUILDING),
            "road" | "gray" | "grey" => Some(Color::ROAD),
            "sidewalk" | "gray80" | "grey80" => Some(Color::SIDEWALK),
            "white" => Some(Color::WHITE),
            _ => None,
        };
        if let Some(c) = named {
            return Ok(c);
        }
        let h = s.strip_prefix('#').filter(|h| h.len() == 6 && h.is_ascii());
        let byte = |i: usize| h.and_then(|h| u8::from_str_radix(&h[i..i + 2], 16).ok());
        match (byte(0), byte(2), byte(4)) {
            (Some(r), Some(g), Some(b)) => Ok(Color::rgb(r, g, b)),
            _ => Err(ParseColorError(s.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names_and_hex() {
        assert_eq!("gray26".parse::<Color>().unwrap(), Color::BUILDING);
        assert_eq!("#0a0B0c".parse::<Color>().unwrap(), Color::rgb(10, 11, 12));
        assert!("#12345".parse::<Color>().is_err());
        assert!("#é2345".parse::<Color>().is_err());
        assert!("mauve".parse::<Color>().is_err());
        assert_eq!(Color::ADO.hex(), "#0000ff");
    }
}
