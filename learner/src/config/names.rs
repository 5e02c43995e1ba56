//! `learner names`: how each setting is called here, in the PPO paper, in SB3 and in CleanRL. The
//! rows come from the settings table ([`super::settings`]).

use std::io::{self, Write};

/// How one config field is called here, in the PPO paper, in SB3 and in CleanRL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NameRow {
    /// `table.key` in this project's TOML; the flag is the key in kebab-case.
    pub field: &'static str,
    /// The PPO paper's (or the study's) symbol; "—" where it has none.
    pub paper: &'static str,
    /// Stable-Baselines3's name; "—" where it has none.
    pub sb3: &'static str,
    /// CleanRL's (ppo_continuous_action.py) name; "—" where it has none.
    pub cleanrl: &'static str,
    /// Other names accepted for the field, in TOML as written and as flags in kebab-case.
    pub aliases: &'static [&'static str],
    /// What the field means here.
    pub meaning: &'static str,
}

/// Every config field with its names in the PPO paper, SB3 and CleanRL, in the order of the TOML file.
pub fn names() -> &'static [NameRow] {
    super::settings::NAMES
}

/// Prints [`names`] as an aligned table, for `learner names`.
pub fn print_names(out: &mut impl Write) -> io::Result<()> {
    let header = ["field", "PPO paper", "SB3", "CleanRL", "aliases", "meaning"].map(String::from);
    let rows: Vec<[String; 6]> = names()
        .iter()
        .map(|r| {
            [
                r.field,
                r.paper,
                r.sb3,
                r.cleanrl,
                &r.aliases.join(", "),
                r.meaning,
            ]
            .map(String::from)
        })
        .collect();
    let mut widths = [0; 6];
    for cells in std::iter::once(&header).chain(&rows) {
        for (width, cell) in widths.iter_mut().zip(cells) {
            *width = (*width).max(cell.chars().count());
        }
    }
    writeln!(
        out,
        "Names of the config fields here and in the PPO paper, Stable-Baselines3 and CleanRL."
    )?;
    writeln!(out, "Aliases are accepted in TOML as written and as flags in kebab-case; \"—\" means no such name.\n")?;
    for cells in std::iter::once(&header).chain(&rows) {
        let line: Vec<String> = cells
            .iter()
            .zip(widths)
            .map(|(cell, width)| format!("{cell:<width$}"))
            .collect();
        writeln!(out, "{}", line.join("  ").trim_end())?;
    }
    Ok(())
}
