//! How the study writes numbers: short step counts, durations, rates and returns, the same in
//! progress lines and in the chapter.

/// 8192 as "8192", 41_250 as "41.2k", 412_672 as "413k", 2_000_000 as "2.00M".
pub fn steps(n: u64) -> String {
    match n {
        0..10_000 => n.to_string(),
        10_000..100_000 => format!("{:.1}k", n as f64 / 1e3),
        100_000..1_000_000 => format!("{:.0}k", n as f64 / 1e3),
        _ => format!("{:.2}M", n as f64 / 1e6),
    }
}

/// "9.1 s", "12 min 05 s", "1 h 02 min".
pub fn duration(seconds: f64) -> String {
    if seconds < 59.95 {
        return format!("{seconds:.1} s");
    }
    let whole = seconds.round() as u64;
    if whole < 3600 {
        format!("{} min {:02} s", whole / 60, whole % 60)
    } else {
        let minutes = (whole + 30) / 60;
        format!("{} h {:02} min", minutes / 60, minutes % 60)
    }
}

/// "45.2k steps/s".
pub fn steps_per_s(rate: f64) -> String {
    if rate >= 1e3 {
        format!("{:.1}k steps/s", rate / 1e3)
    } else {
        format!("{rate:.0} steps/s")
    }
}

/// A return with one decimal.
pub fn value(v: f64) -> String {
    format!("{v:.1}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: each unit switches where the shorter form still shows three digits.
    #[test]
    fn numbers_read_short() {
        assert_eq!(steps(8192), "8192");
        assert_eq!(steps(41_250), "41.2k");
        assert_eq!(steps(412_672), "413k");
        assert_eq!(steps(2_000_896), "2.00M");
        assert_eq!(duration(9.06), "9.1 s");
        assert_eq!(duration(59.96), "1 min 00 s");
        assert_eq!(duration(725.0), "12 min 05 s");
        assert_eq!(duration(3725.0), "1 h 02 min");
        assert_eq!(steps_per_s(45_210.0), "45.2k steps/s");
        assert_eq!(steps_per_s(812.4), "812 steps/s");
    }
}
