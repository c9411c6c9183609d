//! Command-line pieces shared by `hde-train` and the example programs: the
//! flags that say which synthetic sequences to render (or replay).

use clap::Args;
use hde_scene::{ActorKind, Look};

use crate::data::SyntheticSpec;

/// Which synthetic sequences: `gen-synthetic`'s flags, flattened into any
/// command that renders or replays a synthetic set.
#[derive(Args, Debug, Clone)]
pub struct SyntheticArgs {
    /// Seed of the first sequence.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sequences (showing the --actors in turn).
    #[arg(long, default_value_t = 40)]
    pub sequences: u32,
    /// Actor kinds, taken in turn per sequence: `person,car` alternates,
    /// `person` renders persons only.
    #[arg(long, value_delimiter = ',', default_value = "person,car", value_parser = actor_kind)]
    pub actors: Vec<ActorKind>,
    /// Crops per sequence.
    #[arg(long, default_value_t = 24)]
    pub frames: u32,
    /// Simulation frames (30 fps) between crops.
    #[arg(long, default_value_t = 3)]
    pub step: u64,
    /// Rendered image width.
    #[arg(long, default_value_t = 480)]
    pub width: u32,
    /// Rendered image height.
    #[arg(long, default_value_t = 360)]
    pub height: u32,
    /// Camera range, metres: `MIN,MAX` (the scene refuses MIN < 2 or
    /// MAX > 500).
    #[arg(long, value_name = "MIN,MAX", default_value = "5,60", value_parser = min_max)]
    pub range_m: (f64, f64),
    /// Camera elevation above the actor's horizon, degrees: `MIN,MAX`
    /// (within 1–89).
    #[arg(long, value_name = "MIN,MAX", default_value = "5,75", value_parser = min_max)]
    pub elevation_deg: (f64, f64),
    /// How actors are drawn: `blocks` (articulated boxes in saturated
    /// colours; the daemon's synthetic source and the model cards' test
    /// sets) or `street` (persons rounded, in street clothes, coats and
    /// bags, some with a companion beside them; cars unchanged; the
    /// default model's street stage).
    #[arg(long, default_value = "blocks", value_parser = look)]
    pub look: Look,
}

impl SyntheticArgs {
    /// The dataset these flags describe.
    pub fn spec(&self) -> SyntheticSpec {
        SyntheticSpec {
            seed: self.seed,
            sequences: self.sequences,
            frames: self.frames,
            step: self.step,
            width: self.width,
            height: self.height,
            actors: self.actors.clone(),
            range_m: self.range_m,
            elevation_deg: self.elevation_deg,
            look: self.look,
            ..SyntheticSpec::default()
        }
    }
}

/// An actor kind by name (`person`, `car`).
pub fn actor_kind(s: &str) -> Result<ActorKind, String> {
    ActorKind::from_name(s)
        .ok_or_else(|| format!("{s:?} is not an actor kind: expected person or car"))
}

/// A look by name (`blocks`, `street`).
pub fn look(s: &str) -> Result<Look, String> {
    Look::from_name(s).ok_or_else(|| format!("{s:?} is not a look: expected blocks or street"))
}

/// `MIN,MAX`: two numbers separated by a comma.
pub fn min_max(s: &str) -> Result<(f64, f64), String> {
    let number = |t: &str| {
        t.trim()
            .parse::<f64>()
            .map_err(|_| format!("{t:?} is not a number (expected MIN,MAX)"))
    };
    match s.split_once(',') {
        Some((lo, hi)) => Ok((number(lo)?, number(hi)?)),
        None => Err(format!("{s:?} is not MIN,MAX")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_max_takes_two_numbers() {
        assert_eq!(min_max("5,60"), Ok((5.0, 60.0)));
        assert_eq!(min_max(" 2.5 , 7"), Ok((2.5, 7.0)));
        assert_eq!(min_max("5"), Err("\"5\" is not MIN,MAX".into()));
        assert_eq!(
            min_max("5,x"),
            Err("\"x\" is not a number (expected MIN,MAX)".into())
        );
        assert!(min_max("5,6,7").is_err(), "a third number is no number");
    }
}
