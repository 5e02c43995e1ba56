//! The values a checkpoint may hold: finite parameters and normalizer statistics, variances and
//! counts not negative. `save` refuses what `load` would refuse, so a diverged run never replaces
//! a good checkpoint with an unusable one.

use super::schema::{OBS_COUNT, OBS_MEAN, OBS_VAR, REWARD_VAR};
use model::normalize::RunningMeanStd;

/// Names the first value of tensor `name` that a checkpoint cannot hold: a non-finite one, or
/// a negative one where `non_negative` (variances, counts).
pub(super) fn check_values<T: Copy + Into<f64>>(
    name: &str,
    values: &[T],
    non_negative: bool,
) -> Result<(), String> {
    for (index, &value) in values.iter().enumerate() {
        let value: f64 = value.into();
        if !value.is_finite() {
            return Err(format!(
                "{name} holds a non-finite value ({value}) at index {index}"
            ));
        }
        if non_negative && value < 0.0 {
            return Err(format!(
                "{name} holds a negative value ({value}) at index {index}"
            ));
        }
    }
    Ok(())
}

/// Refuses normalizer statistics that would turn every normalized observation or reward into
/// garbage (the actors would then be blamed for the non-finite values).
pub(super) fn check_stats(obs: &RunningMeanStd, reward_var: f64) -> Result<(), String> {
    check_values(OBS_MEAN, &obs.mean, false)?;
    check_values(OBS_VAR, &obs.var, true)?;
    check_values(OBS_COUNT, &[obs.count], true)?;
    check_values(REWARD_VAR, &[reward_var], true)
}
