//! The range checks of single settings (the `check:` of the settings table), and [`require`] for
//! the checks across settings. Each refusal is a [`ConfigError::OutOfRange`] that names the field,
//! its value and the allowed range.

use std::fmt;

use super::ConfigError;

/// Which values a setting allows, and how the allowed range reads in a refusal.
pub(crate) struct Rule<T> {
    allows: Box<dyn Fn(&T) -> bool>,
    allowed: String,
}

/// A rule of `allows`, described as `allowed` ("must be {allowed}").
pub(crate) fn rule<T>(
    allows: impl Fn(&T) -> bool + 'static,
    allowed: impl Into<String>,
) -> Rule<T> {
    Rule {
        allows: Box::new(allows),
        allowed: allowed.into(),
    }
}

/// `>= min`.
pub(crate) fn at_least<T: PartialOrd + fmt::Display + 'static>(min: T) -> Rule<T> {
    let allowed = format!(">= {min}");
    rule(move |value| *value >= min, allowed)
}

/// `<= max`.
pub(crate) fn at_most<T: PartialOrd + fmt::Display + 'static>(max: T) -> Rule<T> {
    let allowed = format!("<= {max}");
    rule(move |value| *value <= max, allowed)
}

/// `>= min and <= max`.
pub(crate) fn between<T: PartialOrd + fmt::Display + 'static>(min: T, max: T) -> Rule<T> {
    let allowed = format!(">= {min} and <= {max}");
    rule(move |value| min <= *value && *value <= max, allowed)
}

/// A finite number above 0.
pub(crate) fn positive() -> Rule<f64> {
    rule(
        |&value: &f64| value.is_finite() && value > 0.0,
        "> 0 and finite",
    )
}

/// A finite number of at least 0.
pub(crate) fn non_negative() -> Rule<f64> {
    rule(
        |&value: &f64| value.is_finite() && value >= 0.0,
        ">= 0 and finite",
    )
}

/// Fails with [`ConfigError::OutOfRange`] naming `field` unless `rule` allows `value`.
pub(crate) fn check<T: Shown>(
    field: &'static str,
    value: &T,
    rule: Rule<T>,
) -> Result<(), ConfigError> {
    require((rule.allows)(value), field, value.shown(), rule.allowed)
}

/// Fails with [`ConfigError::OutOfRange`] naming `field` unless `ok`.
pub(crate) fn require(
    ok: bool,
    field: &'static str,
    value: impl fmt::Display,
    allowed: impl Into<String>,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            field,
            value: value.to_string(),
            allowed: allowed.into(),
        })
    }
}

/// How a value is written in a refusal: numbers as numbers, names and lists as TOML has them.
pub(crate) trait Shown {
    /// The value as the refusal writes it.
    fn shown(&self) -> String;
}

macro_rules! shown_by_display {
    ($($ty:ty),*) => {
        $(impl Shown for $ty {
            fn shown(&self) -> String {
                self.to_string()
            }
        })*
    };
}

shown_by_display!(u64, usize);

impl Shown for f64 {
    /// Plainly where that is short, else in exponent form (1e300 is not 301 digits).
    fn shown(&self) -> String {
        let magnitude = self.abs();
        if magnitude != 0.0 && !(1e-6..1e15).contains(&magnitude) {
            format!("{self:e}")
        } else {
            self.to_string()
        }
    }
}

impl Shown for String {
    fn shown(&self) -> String {
        format!("{self:?}")
    }
}

impl Shown for std::path::PathBuf {
    fn shown(&self) -> String {
        format!("{:?}", self.display().to_string())
    }
}

impl Shown for Vec<usize> {
    fn shown(&self) -> String {
        format!("{self:?}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(result: Result<(), ConfigError>) -> String {
        result.unwrap_err().to_string()
    }

    /// Each rule allows its range, inclusive where it says so, and names it when it refuses.
    #[test]
    fn rules_allow_their_range_and_name_it() {
        assert!(check("a.b", &1usize, at_least(1)).is_ok());
        assert_eq!(
            message(check("a.b", &0usize, at_least(1))),
            "a.b = 0 is out of range: must be >= 1"
        );
        assert!(check("a.b", &5u64, at_most(5)).is_ok());
        assert_eq!(
            message(check("a.b", &6u64, at_most(5))),
            "a.b = 6 is out of range: must be <= 5"
        );
        assert!(check("a.b", &3usize, between(1, 3)).is_ok());
        assert_eq!(
            message(check("a.b", &4usize, between(1, 3))),
            "a.b = 4 is out of range: must be >= 1 and <= 3"
        );
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(check("a.b", &bad, positive()).is_err(), "{bad}");
        }
        assert!(check("a.b", &0.0, non_negative()).is_ok());
    }

    /// Names and lists are written as TOML has them, numbers as numbers.
    #[test]
    fn values_are_shown_as_written() {
        assert_eq!("a/b".to_string().shown(), "\"a/b\"");
        assert_eq!(vec![64, 0].shown(), "[64, 0]");
        assert_eq!(2.0f64.shown(), "2");
        assert_eq!(0.0003f64.shown(), "0.0003");
        assert_eq!(1e300f64.shown(), "1e300");
        assert_eq!((-2.5e-9f64).shown(), "-2.5e-9");
    }
}
