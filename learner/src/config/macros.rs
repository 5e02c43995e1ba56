//! The `settings!` macro, which turns the table in [`super::settings`] into everything the config
//! needs of each setting, and the helpers its expansion calls.
//!
//! One entry of the table
//!
//! ```text
//! /// K: passes over an iteration's samples.
//! epochs: usize, value {
//!     flag: "K: passes over each iteration's samples.",
//!     aliases: ["n_epochs", "update_epochs"],
//!     check: at_least(1),
//!     names: "K", "n_epochs", "update_epochs", "passes over each iteration's samples",
//! }
//! ```
//!
//! gives the config struct's field with its doc line and its TOML form; the override struct's
//! field, which is also the flag `--epochs` with the `flag` text as its help and the aliases
//! accepted in TOML as written and as flags in kebab-case (`--n-epochs`); the field's line in
//! `apply`; its range check in `check`, in the order of the table; and its row of `learner names`.
//! `flag` may be followed by further clap arguments in brackets (`[value_enum]`); `aliases` and
//! `check` may be left out.
//!
//! The word after the type says how the setting is given:
//! - `value`: a value of the type; not given in a layer, it keeps the value below.
//! - `switch`: a bool whose flag alone means true (`--anneal-lr`), or takes `true`/`false`.
//! - `optional`: none unless given (`Option<T>` in the config, left out of its TOML).
//! - `either(other)`: one member of an either-or pair with `other` (`Option<T>` in the config,
//!   left out of its TOML when none); a layer giving either member replaces both.
//! - `off`: a limit that is a number or `"off"` (`Option<T>` in the config, none when off).
//!
//! The config and override structs are built one field at a time (`@config`, `@overrides`),
//! because a field's serde and clap attributes depend on its kind and a macro cannot be called in
//! attribute position.

macro_rules! settings {
    (
        $(
            $(#[doc = $config_doc:tt])*
            [$section:ident] $Config:ident;
            $(#[doc = $overrides_doc:tt])*
            $Overrides:ident {
                $(
                    $(#[doc = $doc:tt])*
                    $field:ident: $ty:ty, $kind:ident $(($other:ident))? {
                        flag: $help:tt $([$($clap:tt)*])?,
                        $(aliases: [$($alias:tt),*],)?
                        $(check: $check:expr,)?
                        names: $paper:tt, $sb3:tt, $cleanrl:tt, $meaning:tt $(,)?
                    }
                )*
            }
        )*
    ) => {
        $(
            settings!(@config
                [
                    $(#[doc = $config_doc])*
                    #[derive(Debug, Clone, PartialEq, serde::Serialize)]
                    pub struct $Config
                ]
                []
                $( $kind [$(#[doc = $doc])*] $field [$ty] )*
            );

            settings!(@overrides
                [
                    $(#[doc = $overrides_doc])*
                    #[derive(Debug, Clone, Default, PartialEq, serde::Deserialize, clap::Args)]
                    #[serde(default, deny_unknown_fields)]
                    pub struct $Overrides
                ]
                []
                $( $kind $help [$($($clap)*)?] [$($($alias),*)?] $field [$ty] )*
            );

            impl $Config {
                /// Replaces the values `given` has; for an either-or pair, a layer giving either
                /// member replaces both.
                pub(super) fn apply(&mut self, given: &$Overrides) {
                    $( settings!(@apply $kind (self.$field) (given.$field) $((given.$other))?); )*
                }

                /// Checks each field on its own; what depends on several fields is checked by
                /// [`super::Config::validate`].
                pub(super) fn check(&self) -> Result<(), $crate::config::ConfigError> {
                    $($(
                        settings!(@check $kind
                            concat!(stringify!($section), ".", stringify!($field)),
                            (self.$field),
                            $check
                        );
                    )?)*
                    Ok(())
                }
            }
        )*

        /// Every setting's row of `learner names`, in the order of the TOML file.
        pub(super) const NAMES: &[$crate::config::NameRow] = &[
            $($(
                $crate::config::NameRow {
                    field: concat!(stringify!($section), ".", stringify!($field)),
                    paper: $paper,
                    sb3: $sb3,
                    cleanrl: $cleanrl,
                    aliases: &[$($($alias),*)?],
                    meaning: $meaning,
                },
            )*)*
        ];
    };

    (@config [$($head:tt)*] [$($done:tt)*]) => {
        $($head)* { $($done)* }
    };
    (@config $head:tt [$($done:tt)*] value [$($doc:tt)*] $field:ident [$ty:ty] $($rest:tt)*) => {
        settings!(@config $head [$($done)* $($doc)* pub $field: $ty,] $($rest)*);
    };
    (@config $head:tt [$($done:tt)*] switch [$($doc:tt)*] $field:ident [$ty:ty] $($rest:tt)*) => {
        settings!(@config $head [$($done)* $($doc)* pub $field: $ty,] $($rest)*);
    };
    (@config $head:tt [$($done:tt)*] optional [$($doc:tt)*] $field:ident [$ty:ty] $($rest:tt)*) => {
        settings!(@config $head [
            $($done)*
            $($doc)*
            #[serde(skip_serializing_if = "Option::is_none")]
            pub $field: Option<$ty>,
        ] $($rest)*);
    };
    (@config $head:tt [$($done:tt)*] either [$($doc:tt)*] $field:ident [$ty:ty] $($rest:tt)*) => {
        settings!(@config $head [
            $($done)*
            $($doc)*
            #[serde(skip_serializing_if = "Option::is_none")]
            pub $field: Option<$ty>,
        ] $($rest)*);
    };
    (@config $head:tt [$($done:tt)*] off [$($doc:tt)*] $field:ident [$ty:ty] $($rest:tt)*) => {
        settings!(@config $head [
            $($done)*
            $($doc)*
            #[serde(serialize_with = "crate::config::number_or_off::serialize")]
            pub $field: Option<$ty>,
        ] $($rest)*);
    };

    (@overrides [$($head:tt)*] [$($done:tt)*]) => {
        $($head)* { $($done)* }
    };
    (@overrides $head:tt [$($done:tt)*]
        switch $help:tt [$($clap:tt)*] [$($alias:tt),*] $field:ident [$ty:ty] $($rest:tt)*
    ) => {
        settings!(@overrides $head [
            $($done)*
            #[doc = $help]
            #[serde($(alias = $alias),*)]
            #[arg(
                long,
                visible_aliases = $crate::config::macros::flag_aliases([$($crate::config::macros::kebab!($alias)),*]),
                num_args = 0..=1,
                default_missing_value = "true",
                value_name = "BOOL",
                $($clap)*
            )]
            pub $field: Option<$ty>,
        ] $($rest)*);
    };
    (@overrides $head:tt [$($done:tt)*]
        off $help:tt [$($clap:tt)*] [$($alias:tt),*] $field:ident [$ty:ty] $($rest:tt)*
    ) => {
        settings!(@overrides $head [
            $($done)*
            #[doc = $help]
            #[serde($(alias = $alias,)* deserialize_with = "crate::config::number_or_off::deserialize")]
            #[arg(
                long,
                visible_aliases = $crate::config::macros::flag_aliases([$($crate::config::macros::kebab!($alias)),*]),
                value_parser = $crate::config::parse_number_or_off,
                value_name = "NUMBER|off",
                $($clap)*
            )]
            pub $field: Option<$crate::config::number_or_off::NumberOrOff>,
        ] $($rest)*);
    };
    // `value`, `optional` and `either`: the flag and the TOML key take a value of the type.
    (@overrides $head:tt [$($done:tt)*]
        $kind:ident $help:tt [$($clap:tt)*] [$($alias:tt),*] $field:ident [$ty:ty] $($rest:tt)*
    ) => {
        settings!(@overrides $head [
            $($done)*
            #[doc = $help]
            #[serde($(alias = $alias),*)]
            #[arg(
                long,
                visible_aliases = $crate::config::macros::flag_aliases([$($crate::config::macros::kebab!($alias)),*]),
                $($clap)*
            )]
            pub $field: Option<$ty>,
        ] $($rest)*);
    };

    (@apply optional ($target:expr) ($given:expr)) => {
        $crate::config::macros::set(&mut $target, &$given.clone().map(Some))
    };
    (@apply either ($target:expr) ($given:expr) ($other:expr)) => {
        $crate::config::macros::set_either(&mut $target, &$given, $other.is_some())
    };
    // `value`, `switch` and `off`: the override holds exactly the config's type.
    (@apply $kind:ident ($target:expr) ($given:expr)) => {
        $crate::config::macros::set(&mut $target, &$given)
    };

    (@check value $field:expr, ($value:expr), $rule:expr) => {
        $crate::config::rules::check($field, &$value, $rule)?
    };
    (@check switch $field:expr, ($value:expr), $rule:expr) => {
        $crate::config::rules::check($field, &$value, $rule)?
    };
    // `optional`, `either` and `off`: none is not checked (not given, or switched off).
    (@check $kind:ident $field:expr, ($value:expr), $rule:expr) => {
        if let Some(value) = &$value {
            $crate::config::rules::check($field, value, $rule)?
        }
    };
}

pub(super) use settings;

/// `snake` with each `_` replaced by `-`, the form of an alias as a flag. Evaluated at compile
/// time, so that clap gets the `&'static str` it keeps.
macro_rules! kebab {
    ($snake:expr) => {{
        const SNAKE: &str = $snake;
        const BYTES: [u8; SNAKE.len()] = $crate::config::macros::kebab_bytes(SNAKE);
        const KEBAB: &str = match ::std::str::from_utf8(&BYTES) {
            Ok(kebab) => kebab,
            Err(_) => panic!("replacing ASCII bytes keeps UTF-8 valid"),
        };
        KEBAB
    }};
}

pub(crate) use kebab;

/// The bytes of `snake` with each `_` replaced by `-`; `N` is its length.
pub(crate) const fn kebab_bytes<const N: usize>(snake: &str) -> [u8; N] {
    let snake = snake.as_bytes();
    let mut kebab = [0; N];
    let mut i = 0;
    while i < N {
        kebab[i] = if snake[i] == b'_' { b'-' } else { snake[i] };
        i += 1;
    }
    kebab
}

/// The aliases of a flag, typed even when there are none.
pub(crate) fn flag_aliases<const N: usize>(aliases: [&'static str; N]) -> [&'static str; N] {
    aliases
}

/// Sets `target` to the given value, if any.
pub(crate) fn set<T: Clone>(target: &mut T, given: &Option<T>) {
    if let Some(value) = given {
        *target = value.clone();
    }
}

/// Sets one member of an either-or pair to the layer's value, given or not, when the layer gives
/// either member, so that the layer replaces the whole pair of the layers below.
pub(crate) fn set_either<T: Clone>(target: &mut Option<T>, given: &Option<T>, other_given: bool) {
    if given.is_some() || other_given {
        *target = given.clone();
    }
}
