//! Is the disk still levitated? A check of the disk against the gap geometry (eq. 1 at the
//! electrode centroids, and the rim), run by the plant every tick on every engine.
//!
//! Levitation is lost (and stays lost: the verdict is latched) when, after the disk has
//! levitated,
//! - it leaves the physical gap: the height at a centroid or a rim point reaches ±h;
//! - on an engine with landing stops, it touches them;
//! - on the sampled engine, it leaves the linear model's range: a height beyond
//!   [`LINEAR_RANGE_OF_GAP`]·h. There the parallel-plate force 1/(h ∓ Δ)² differs from its
//!   linearization by about 3(Δ/h)², 19 % at Δ = h/4, so the sampled trajectory no longer
//!   describes the disk.
//!
//! A disk started on the stops (`--initial rest`) is not lost before it has levitated, that
//! is before its largest height came within [`LINEAR_RANGE_OF_GAP`]·h of the centre once.
//! Any other start is levitated from the first tick.
use levsim_model::geometry::Geometry;

/// The sampled model is trusted up to this fraction of the gap h from the centre.
pub const LINEAR_RANGE_OF_GAP: f64 = 0.25;

/// Why levitation was declared lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossCause {
    /// The disk reached an electrode plate (|height| ≥ h).
    LeftGap,
    /// The disk touched the landing stops after it had levitated.
    Touchdown,
    /// The sampled engine's linear range was left (|height| > h/4).
    LinearRange,
}

impl LossCause {
    /// The code published as the event's channel.
    pub fn code(self) -> u32 {
        match self {
            LossCause::LeftGap => 0,
            LossCause::Touchdown => 1,
            LossCause::LinearRange => 2,
        }
    }

    /// The cause a published code names (the inverse of [`LossCause::code`]).
    pub fn from_code(code: u32) -> Option<Self> {
        [
            LossCause::LeftGap,
            LossCause::Touchdown,
            LossCause::LinearRange,
        ]
        .into_iter()
        .find(|c| c.code() == code)
    }

    pub fn describe(self) -> &'static str {
        match self {
            LossCause::LeftGap => "the disk reached an electrode plate",
            LossCause::Touchdown => "the disk touched the landing stops",
            LossCause::LinearRange => "the disk left the sampled model's linear range (h/4)",
        }
    }
}

/// The per-tick levitation check (no allocation).
#[derive(Debug, Clone)]
pub struct LevitationMonitor {
    geo: Geometry,
    /// Check the linear range (sampled engine).
    linear: bool,
    armed: bool,
    lost: Option<(u64, LossCause)>,
    /// The rim points checked besides the four centroids (m).
    rim: [(f64, f64); 8],
}

impl LevitationMonitor {
    /// `linear`: the engine is the small-signal sampled model; `from_rest`: the disk starts
    /// on the landing stops.
    pub fn new(geo: Geometry, linear: bool, from_rest: bool) -> Self {
        let r = geo.radius_m;
        let rim = std::array::from_fn(|i| {
            let a = i as f64 * std::f64::consts::FRAC_PI_4;
            (r * a.cos(), r * a.sin())
        });
        Self {
            geo,
            linear,
            armed: !from_rest,
            lost: None,
            rim,
        }
    }

    /// The largest |height| of the disk at the centroids and the rim (m).
    pub fn max_height_m(&self, q: &[f64; 5]) -> f64 {
        let c = self.geo.centroid_heights_m(q);
        let rim = self
            .rim
            .iter()
            .map(|&(x, y)| self.geo.local_height_m(q, x, y));
        c.into_iter().chain(rim).fold(0.0f64, |m, h| {
            // a non-finite height counts as out of the gap
            if h.is_finite() {
                m.max(h.abs())
            } else {
                f64::INFINITY
            }
        })
    }

    /// An initial condition the run can start from: unless it starts at rest, the disk is
    /// inside the gap (checked before any process starts; a disk beyond a plate would end
    /// the run at t = 0).
    pub fn check_initial(&self, init: &crate::Initial) -> Result<(), String> {
        let height = self.max_height_m(&init.q);
        if init.rest || height < self.geo.gap_m {
            return Ok(());
        }
        Err(format!(
            "--initial {init}: the disk would start {:.1} µm from the mid-plane (at its centroids or rim), beyond the {:.1} µm gap",
            height * 1e6,
            self.geo.gap_m * 1e6
        ))
    }

    /// Checks tick `seq`; returns the cause the first time levitation is lost.
    pub fn check(&mut self, seq: u64, q: &[f64; 5], touchdown: bool) -> Option<LossCause> {
        if self.lost.is_some() {
            return None;
        }
        let h = self.geo.gap_m;
        let height = self.max_height_m(q);
        let within_range = height <= LINEAR_RANGE_OF_GAP * h;
        if !self.armed {
            self.armed = within_range && !touchdown;
        }
        let cause = if height >= h {
            Some(LossCause::LeftGap)
        } else if !self.armed {
            None
        } else if touchdown {
            Some(LossCause::Touchdown)
        } else if self.linear && !within_range {
            Some(LossCause::LinearRange)
        } else {
            None
        };
        if let Some(c) = cause {
            self.lost = Some((seq, c));
        }
        cause
    }

    /// The tick and cause of the loss, if it happened.
    pub fn lost(&self) -> Option<(u64, LossCause)> {
        self.lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_initial_condition_beyond_the_gap_is_refused_before_the_run() {
        let geo = Geometry::new(&levsim_model::params::Params::default());
        let m = LevitationMonitor::new(geo, false, false);
        let at = |s: &str| m.check_initial(&s.parse().unwrap());
        assert_eq!(at("z=1e-6,phi=1e-4"), Ok(()));
        assert_eq!(at("rest"), Ok(()));
        let e = at("z=2e-3").unwrap_err();
        assert!(e.contains("2000.0 µm") && e.contains("134.0 µm gap"), "{e}");
        // a tilt of 4 mrad lifts the rim (r = 41 mm) by 164 µm
        assert!(at("theta=4e-3").is_err());
    }
    use levsim_model::params::Params;

    fn monitor(linear: bool) -> LevitationMonitor {
        LevitationMonitor::new(Geometry::new(&Params::default()), linear, false)
    }

    #[test]
    fn every_cause_is_read_back_from_its_code() {
        for c in [
            LossCause::LeftGap,
            LossCause::Touchdown,
            LossCause::LinearRange,
        ] {
            assert_eq!(LossCause::from_code(c.code()), Some(c));
        }
        assert_eq!(LossCause::from_code(3), None);
    }

    #[test]
    fn a_centred_disk_is_levitated_and_a_tilted_rim_is_checked() {
        let mut m = monitor(true);
        assert_eq!(m.check(0, &[0.0; 5], false), None);
        // φ = 1 mrad: the rim (41 mm) moves 41 µm > h/4 = 33.5 µm, the centroids only 16 µm
        let q = [0.0, 0.0, 0.0, 0.0, 1e-3];
        assert_eq!(m.check(1, &q, false), Some(LossCause::LinearRange));
        assert_eq!(m.lost(), Some((1, LossCause::LinearRange)));
        assert_eq!(m.check(2, &[0.0; 5], false), None, "latched, reported once");
    }

    #[test]
    fn nonlinear_engines_are_lost_only_at_the_plates_or_stops() {
        let mut m = monitor(false);
        assert_eq!(m.check(0, &[0.0; 5], false), None);
        assert_eq!(m.check(1, &[0.0, 0.0, 60e-6, 0.0, 0.0], false), None);
        assert_eq!(
            m.check(2, &[0.0, 0.0, -70e-6, 0.0, 0.0], true),
            Some(LossCause::Touchdown)
        );
        let mut m = monitor(false);
        assert_eq!(
            m.check(0, &[0.0, 0.0, f64::NAN, 0.0, 0.0], false),
            Some(LossCause::LeftGap)
        );
    }

    #[test]
    fn a_disk_starting_on_the_stops_is_not_lost_before_it_lifts() {
        let mut m = LevitationMonitor::new(Geometry::new(&Params::default()), false, true);
        let rest = [0.0, 0.0, -70e-6, 0.0, 0.0];
        for k in 0..10 {
            assert_eq!(m.check(k, &rest, true), None);
        }
        assert_eq!(m.check(10, &[0.0, 0.0, -20e-6, 0.0, 0.0], false), None);
        assert_eq!(m.check(11, &rest, true), Some(LossCause::Touchdown));
    }
}
