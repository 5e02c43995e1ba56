//! A limit that can be switched off (`value_clip`, `max_grad_norm`, `target_kl`) is a number or
//! `"off"`, in TOML, which has no null, and on the command line.

use serde::de::{self, Deserializer, Unexpected, Visitor};
use serde::Serializer;
use std::fmt;

/// The word that switches a limit off.
pub const OFF: &str = "off";

/// A limit's value given on the command line or in a file; `None` is `off`. Named so that clap does
/// not read `Option<Option<f64>>` as a flag whose value may be left out.
pub type NumberOrOff = Option<f64>;

/// Parses a command-line value of a limit that can be switched off: a number, or `off` for `None`.
pub fn parse_number_or_off(text: &str) -> Result<Option<f64>, String> {
    if text == OFF {
        return Ok(None);
    }
    text.parse()
        .map(Some)
        .map_err(|_| format!("expected a number or \"{OFF}\", got {text:?}"))
}

/// The limit as TOML: its number, or "off".
pub fn serialize<S: Serializer>(value: &Option<f64>, serializer: S) -> Result<S::Ok, S::Error> {
    match value {
        Some(number) => serializer.serialize_f64(*number),
        None => serializer.serialize_str(OFF),
    }
}

/// A present key gives `Some`: `Some(None)` for "off"; a missing key stays `None` by `serde(default)`.
pub fn deserialize<'de, D: Deserializer<'de>>(
    deserializer: D,
) -> Result<Option<Option<f64>>, D::Error> {
    deserializer.deserialize_any(NumberOrOffVisitor).map(Some)
}

struct NumberOrOffVisitor;

impl Visitor<'_> for NumberOrOffVisitor {
    type Value = Option<f64>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "a number or \"{OFF}\"")
    }

    fn visit_f64<E: de::Error>(self, value: f64) -> Result<Self::Value, E> {
        Ok(Some(value))
    }

    fn visit_i64<E: de::Error>(self, value: i64) -> Result<Self::Value, E> {
        Ok(Some(value as f64))
    }

    fn visit_u64<E: de::Error>(self, value: u64) -> Result<Self::Value, E> {
        Ok(Some(value as f64))
    }

    fn visit_str<E: de::Error>(self, value: &str) -> Result<Self::Value, E> {
        if value == OFF {
            Ok(None)
        } else {
            Err(E::invalid_value(Unexpected::Str(value), &self))
        }
    }
}
