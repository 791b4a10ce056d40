//! A link's servo node: both joint laws configured, the active one chosen at run time.

use momac_types::config::{JointsConfig, PBiasGains, PiGains};
use momac_types::msg::JointLaw;

use super::{GainError, MotorPolarity, PBiasLaw, PiLaw, ServoLaw};

/// One arm link's servo node (SPEC §1, §6). It holds both laws the thesis ran on the links —
/// the PI of eq 6.9 and the P + bias of eq 7.47–7.48 — with their gains, and runs the one the
/// PC selects ([`JointLaw`], relayed by the main controller in each command), so the law can
/// be switched at run time as the thesis did between fig 7.15 and fig 7.20.
///
/// Switching to another law resets it: the PI's integrator starts from zero rather than from a
/// sum accumulated under a different loop.
///
/// The node knows its motor's [`MotorPolarity`]: the PI's output and the P + bias law's
/// proportional term are multiplied by its sign, the raw bias lines are not. The constructors
/// without a polarity build direct nodes (the laws as printed).
#[derive(Debug, Clone, PartialEq)]
pub struct JointServo {
    law: JointLaw,
    polarity: MotorPolarity,
    pi: PiLaw,
    p_bias: PBiasLaw,
}

/// A link's gains in `JointsConfig` cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("link {link} ({key})")]
pub struct LinkGainError {
    /// The link, 1 or 2.
    pub link: u8,
    /// The config table the bad gains come from (`joints.pi`, `joints.p_bias`).
    pub key: &'static str,
    /// What is wrong with them.
    #[source]
    pub source: GainError,
}

impl JointServo {
    /// A node running `law`, with the PI and P + bias gains of its link, both saturating at
    /// ±`pwm_limit_counts` (1..=512).
    pub fn new(
        law: JointLaw,
        pi: PiGains,
        p_bias: PBiasGains,
        pwm_limit_counts: i16,
    ) -> Result<Self, GainError> {
        Ok(Self {
            law,
            polarity: MotorPolarity::Direct,
            pi: PiLaw::new(pi, pwm_limit_counts)?,
            p_bias: PBiasLaw::new(p_bias, pwm_limit_counts)?,
        })
    }

    /// The two link nodes of `joints` (link 1 first), each starting with `joints.law`, both
    /// saturating at ±`pwm_limit_counts` (`RobotConfig::pwm_limit`). The error names the link
    /// and the table.
    pub fn links(joints: &JointsConfig, pwm_limit_counts: i16) -> Result<[Self; 2], LinkGainError> {
        Self::links_wired(joints, pwm_limit_counts, [MotorPolarity::Direct; 2])
    }

    /// The two link nodes of `joints` as [`links`](Self::links) builds them, for motors wired
    /// with `polarity` (link 1 first).
    pub fn links_wired(
        joints: &JointsConfig,
        pwm_limit_counts: i16,
        polarity: [MotorPolarity; 2],
    ) -> Result<[Self; 2], LinkGainError> {
        let node = |i: usize| -> Result<Self, LinkGainError> {
            let link = i as u8 + 1;
            let pi =
                PiLaw::new(joints.pi[i], pwm_limit_counts).map_err(|source| LinkGainError {
                    link,
                    key: "joints.pi",
                    source,
                })?;
            let p_bias = PBiasLaw::with_polarity(joints.p_bias[i], pwm_limit_counts, polarity[i])
                .map_err(|source| LinkGainError {
                link,
                key: "joints.p_bias",
                source,
            })?;
            Ok(Self {
                law: joints.law,
                polarity: polarity[i],
                pi,
                p_bias,
            })
        };
        Ok([node(0)?, node(1)?])
    }

    /// The law running now.
    pub fn law(&self) -> JointLaw {
        self.law
    }

    /// Runs `law` from the next [`step`](ServoLaw::step) on. A change resets the law switched
    /// to; selecting the running law again changes nothing (the PC repeats it every command).
    pub fn select(&mut self, law: JointLaw) {
        if law != self.law {
            self.law = law;
            self.reset();
        }
    }

    /// The motor wiring the node's feedback is signed for.
    pub fn polarity(&self) -> MotorPolarity {
        self.polarity
    }

    /// The same node for a motor wired with `polarity` (the PI's state is kept).
    pub fn with_polarity(mut self, polarity: MotorPolarity) -> Self {
        self.polarity = polarity;
        self.p_bias = PBiasLaw::with_polarity(
            self.p_bias.gains(),
            self.p_bias.pwm_limit_counts(),
            polarity,
        )
        .expect("the law's own Q16 gains are valid");
        self
    }

    /// The PI law.
    pub fn pi(&self) -> &PiLaw {
        &self.pi
    }

    /// The P + bias law.
    pub fn p_bias(&self) -> &PBiasLaw {
        &self.p_bias
    }

    /// New PI gains (the integrator is cleared). On an error nothing changes.
    pub fn set_pi_gains(&mut self, gains: PiGains) -> Result<(), GainError> {
        self.pi.set_gains(gains)
    }

    /// New P + bias gains, same limit and polarity. On an error nothing changes.
    pub fn set_p_bias_gains(&mut self, gains: PBiasGains) -> Result<(), GainError> {
        self.p_bias =
            PBiasLaw::with_polarity(gains, self.p_bias.pwm_limit_counts(), self.polarity)?;
        Ok(())
    }
}

impl ServoLaw for JointServo {
    fn step(&mut self, reference_counts: i16, measured_counts: i16) -> i16 {
        match self.law {
            // The PI is odd-symmetric with a symmetric limit: negating its output is the PI of
            // the negated error, anti-windup included.
            JointLaw::Pi => {
                let u = self.pi.step(reference_counts, measured_counts);
                (self.polarity.sign() * i32::from(u)) as i16
            }
            JointLaw::PBias => self.p_bias.step(reference_counts, measured_counts),
        }
    }

    /// Clears both laws (only the PI has anything to clear), as on Stop.
    fn reset(&mut self) {
        self.pi.reset();
        self.p_bias.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::config::BiasLine;
    use std::error::Error as _;

    fn nodes() -> [JointServo; 2] {
        JointServo::links(&JointsConfig::default(), 512).unwrap()
    }

    #[test]
    fn links_take_the_configured_law_and_gains() {
        let [l1, l2] = nodes();
        assert_eq!(l1.law(), JointLaw::PBias);
        assert_eq!(l1.pi().gains(), PiGains { kp: 1200, ki: 4 });
        assert_eq!(l2.pi().gains(), PiGains { kp: 1400, ki: 6 });
        assert_eq!(l1.p_bias().kp(), 1200);
        assert_eq!(l2.p_bias().kp(), 1400);
        let cfg = JointsConfig {
            law: JointLaw::Pi,
            ..JointsConfig::default()
        };
        let [l1, _] = JointServo::links(&cfg, 300).unwrap();
        assert_eq!(l1.law(), JointLaw::Pi);
        assert_eq!(l1.pi().pwm_limit_counts(), 300);
        assert_eq!(l1.p_bias().pwm_limit_counts(), 300);
    }

    #[test]
    fn runs_the_selected_law() {
        let [mut node, _] = nodes();
        let p_bias = node.p_bias().clone();
        // P + bias: the pure law's value.
        assert_eq!(node.step(500, 420), p_bias.effort(500, 420));
        node.select(JointLaw::Pi);
        assert_eq!(node.law(), JointLaw::Pi);
        // PI: (1200·80 + 4·80)/256 = 376.25.
        assert_eq!(node.step(500, 420), 376);
        assert_eq!(node.pi().integrator_counts(), 80);
    }

    #[test]
    fn switching_laws_resets_and_reselecting_does_not() {
        let [mut node, _] = nodes();
        node.select(JointLaw::Pi);
        node.step(520, 500);
        node.step(520, 500);
        assert_eq!(node.pi().integrator_counts(), 40);
        // The PC repeats the law in every command: no reset.
        node.select(JointLaw::Pi);
        assert_eq!(node.pi().integrator_counts(), 40);
        // Away and back: the PI starts from zero.
        node.select(JointLaw::PBias);
        node.select(JointLaw::Pi);
        assert_eq!(node.pi().integrator_counts(), 0);
        node.step(520, 500);
        node.reset();
        assert_eq!(node.pi().integrator_counts(), 0);
    }

    #[test]
    fn gain_changes_validate_and_reset() {
        let [mut node, _] = nodes();
        node.select(JointLaw::Pi);
        node.step(520, 500);
        node.set_pi_gains(PiGains { kp: 800, ki: 10 }).unwrap();
        assert_eq!(node.pi().integrator_counts(), 0);
        assert!(node.set_pi_gains(PiGains { kp: 800, ki: -1 }).is_err());
        assert_eq!(node.pi().gains(), PiGains { kp: 800, ki: 10 });
        let before = node.p_bias().clone();
        let bad = PBiasGains {
            bias_plus: BiasLine {
                slope: f64::NAN,
                offset: 0.0,
            },
            ..JointsConfig::default().p_bias[0]
        };
        assert!(node.set_p_bias_gains(bad).is_err());
        assert_eq!(node.p_bias(), &before);
    }

    #[test]
    fn reversed_nodes_negate_the_feedback_but_not_the_bias() {
        let cfg = JointsConfig {
            law: JointLaw::Pi,
            ..JointsConfig::default()
        };
        let wiring = [MotorPolarity::Reversed, MotorPolarity::Direct];
        let [mut rev, mut dir] = JointServo::links_wired(&cfg, 512, wiring).unwrap();
        assert_eq!(rev.polarity(), MotorPolarity::Reversed);
        assert_eq!(dir.polarity(), MotorPolarity::Direct);
        // PI: −(1200·80 + 4·80)/256 = −376; the integrator still counts the error as positive.
        assert_eq!(rev.step(500, 420), -376);
        assert_eq!(rev.pi().integrator_counts(), 80);
        // (1400·80 + 6·80)/256 = 439.4.
        assert_eq!(dir.step(500, 420), 439);
        // P + bias: the proportional term flips, the raw line does not (−375 − 162.76).
        rev.select(JointLaw::PBias);
        assert_eq!(rev.step(500, 420), -512);
        assert_eq!(rev.step(430, 420), -210);
        assert_eq!(rev.p_bias().polarity(), MotorPolarity::Reversed);
        // New gains keep the wiring; re-wiring a node rebuilds its P + bias law.
        rev.set_p_bias_gains(JointsConfig::default().p_bias[0])
            .unwrap();
        assert_eq!(rev.step(430, 420), -210);
        let back = rev.clone().with_polarity(MotorPolarity::Direct);
        assert_eq!(back.p_bias().effort(430, 420), -116);
        assert_eq!(back.p_bias().gains(), rev.p_bias().gains());
    }

    #[test]
    fn a_bad_link_is_named() {
        let mut cfg = JointsConfig::default();
        cfg.p_bias[1].bias_minus.offset = f64::INFINITY;
        let err = JointServo::links(&cfg, 512).unwrap_err();
        assert_eq!(err.link, 2);
        assert_eq!(err.key, "joints.p_bias");
        assert_eq!(err.to_string(), "link 2 (joints.p_bias)");
        assert_eq!(
            err.source().unwrap().to_string(),
            "bias_minus.offset = inf is not finite"
        );

        let mut cfg = JointsConfig::default();
        cfg.pi[0].kp = -3;
        let err = JointServo::links(&cfg, 512).unwrap_err();
        assert_eq!((err.link, err.key), (1, "joints.pi"));
        assert!(JointServo::links(&JointsConfig::default(), 0).is_err());
    }
}
