//! Bayer colour-filter-array layouts.

use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// The 2×2 colour-filter layout of a raw colour sensor, named by its top-left 2×2 block read
/// row by row (so `Rggb` has red at `(0, 0)`, green at `(1, 0)` and `(0, 1)`, blue at `(1, 1)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CfaPattern {
    Rggb,
    Bggr,
    Grbg,
    Gbrg,
}

/// A colour channel index: 0 = red, 1 = green, 2 = blue.
pub type Channel = usize;

impl CfaPattern {
    /// The channel sampled at pixel `(x, y)`.
    #[inline]
    pub fn channel_at(self, x: usize, y: usize) -> Channel {
        let i = (y & 1) * 2 + (x & 1);
        let layout: [Channel; 4] = match self {
            CfaPattern::Rggb => [0, 1, 1, 2],
            CfaPattern::Bggr => [2, 1, 1, 0],
            CfaPattern::Grbg => [1, 0, 2, 1],
            CfaPattern::Gbrg => [1, 2, 0, 1],
        };
        layout[i]
    }

    /// Parse `rggb`, `bggr`, `grbg` or `gbrg` (any case).
    pub fn parse(s: &str) -> Result<Self, CoreError> {
        match s.to_ascii_lowercase().as_str() {
            "rggb" => Ok(CfaPattern::Rggb),
            "bggr" => Ok(CfaPattern::Bggr),
            "grbg" => Ok(CfaPattern::Grbg),
            "gbrg" => Ok(CfaPattern::Gbrg),
            _ => Err(CoreError::BayerName(s.to_string())),
        }
    }

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            CfaPattern::Rggb => "rggb",
            CfaPattern::Bggr => "bggr",
            CfaPattern::Grbg => "grbg",
            CfaPattern::Gbrg => "gbrg",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layout_has_one_red_one_blue_two_green() {
        for p in [
            CfaPattern::Rggb,
            CfaPattern::Bggr,
            CfaPattern::Grbg,
            CfaPattern::Gbrg,
        ] {
            let mut n = [0; 3];
            for y in 0..2 {
                for x in 0..2 {
                    n[p.channel_at(x, y)] += 1;
                }
            }
            assert_eq!(n, [1, 2, 1], "{p:?}");
            assert_eq!(CfaPattern::parse(p.name()).unwrap(), p);
            // 2×2 periodic
            assert_eq!(p.channel_at(0, 0), p.channel_at(2, 4));
        }
        assert!(CfaPattern::parse("rgbg").is_err());
    }
}
