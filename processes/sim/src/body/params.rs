//! Everything `config/physics.toml` holds: the simulated robot's masses, motors, friction,
//! springs, sensing chain and loop periods. [`BodyParams::default`] is the shipped file (a test
//! keeps them equal); the file's comments say where each number comes from.

use crate::firmware::MotorPolarity;

/// Standard gravity used by the arm model, m/s².
pub const GRAVITY_M_S2: f64 = 9.81;

/// The velocity counts per wheel rad/s of the shipped parameters: the back-EMF `K·ω` (K = 1.8
/// V·s/rad) through the armature divider (1/6) into the 10-bit ADC (1024 codes over 5 V),
/// `1.8 · 1024 / (5 · 6)` = 61.44. [`BodyParams::emf_counts_per_rad_s`] computes it from any
/// parameters; the bridge converts rim speed to wheel references with it.
pub const DEFAULT_EMF_COUNTS_PER_RAD_S: f64 = 1.8 * (1024.0 / 5.0 / 6.0);

/// The simulated body's parameters (`config/physics.toml`). Geometry (link lengths, wheel
/// radius, track, potentiometer lines, servo ranges) is `robot.toml`'s; the laws' gains are
/// `controller.toml`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyParams {
    /// Loop periods.
    pub timing: TimingParams,
    /// The node's measurement chain (thesis §2.3).
    pub sensing: SensingParams,
    /// The platform's rigid body (eq 3.17).
    pub platform: PlatformParams,
    /// Both wheel drives (same motor, same friction).
    pub wheels: WheelParams,
    /// Link 1 and link 2.
    pub links: [LinkParams; 2],
    /// The gripper's hobby servos.
    pub servos: ServoParams,
}

/// Loop periods, µs. The physics step must divide the node period and the servo frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimingParams {
    /// The servo nodes' control period (the laws run once per period), µs.
    pub node_period_us: u32,
    /// The physics integration step, µs (≤ 1000).
    pub physics_step_us: u32,
    /// The hobby servos' pulse period: a new pulse width takes effect at most this often, µs
    /// (thesis §2.3: a 1–2 ms pulse every 40 ms).
    pub servo_frame_us: u32,
}

/// The servo node's analogue measurement chain (thesis §2.3, eq 2.1–2.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensingParams {
    /// The armature voltage is divided by this before the ADC (thesis: gain 1/6).
    pub armature_divider: f64,
    /// Bias added to the armature and current channels to make them unipolar, V (2.5).
    pub bias_v: f64,
    /// ADC reference: 1024 codes over this many volts (5).
    pub adc_ref_v: f64,
    /// Current shunt, Ω (0.01).
    pub shunt_ohm: f64,
    /// Current amplifier gain (48).
    pub current_gain: f64,
    /// Corner of the first-order low-pass on both channels, Hz (162).
    pub filter_hz: f64,
}

/// The platform as a rigid body on its wheels (eq 3.17–3.23).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformParams {
    /// Total mass, arm and cameras included, kg (`m_v`).
    pub mass_kg: f64,
    /// Yaw moment of inertia about the mid-axle point, kg·m² (`I_v`).
    pub yaw_inertia_kg_m2: f64,
}

/// A PMDC motor and its gearbox, referred to the output shaft (eq 6.1–6.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorParams {
    /// Back-EMF constant at the output, V·s/rad; also the torque constant, N·m/A (SI).
    pub back_emf_v_s_per_rad: f64,
    /// Armature resistance, Ω.
    pub resistance_ohm: f64,
    /// Viscous friction at the output, N·m·s/rad (`B` of eq 6.3).
    pub viscous_nm_s_per_rad: f64,
}

impl MotorParams {
    /// Armature current, A, at terminal voltage `volts` and output speed `omega_rad_s`
    /// (eq 6.1 with `L = 0`, as eq 6.7 neglects it, and eq 6.4).
    pub fn current_a(&self, volts: f64, omega_rad_s: f64) -> f64 {
        (volts - self.back_emf_v_s_per_rad * omega_rad_s) / self.resistance_ohm
    }

    /// Output torque of a current, N·m (eq 6.2, `K_t = K` in SI units).
    pub fn torque_nm(&self, current_a: f64) -> f64 {
        self.back_emf_v_s_per_rad * current_a
    }

    /// The output torque at rest per PWM count of effort, N·m: `K/R · 12/512`.
    pub fn stall_nm_per_effort(&self) -> f64 {
        self.back_emf_v_s_per_rad / self.resistance_ohm * crate::firmware::SUPPLY_VOLTS
            / f64::from(crate::firmware::EFFORT_MAX_COUNTS)
    }

    /// Output speed with no load at `volts`, rad/s (viscous friction only): eq 6.7 in steady
    /// state, `K·V / (R·B + K²)`.
    pub fn no_load_rad_s(&self, volts: f64) -> f64 {
        let k = self.back_emf_v_s_per_rad;
        k * volts / (self.resistance_ohm * self.viscous_nm_s_per_rad + k * k)
    }
}

/// Both wheel drives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelParams {
    /// The gear motor, referred to the wheel axle.
    pub motor: MotorParams,
    /// Rotor (through the gear) and wheel inertia about the axle, kg·m².
    pub inertia_kg_m2: f64,
    /// Coulomb friction while turning (gear and rolling resistance), N·m at the wheel.
    pub kinetic_nm: f64,
    /// Breakaway friction from rest, N·m at the wheel (≥ `kinetic_nm`).
    pub static_nm: f64,
}

/// One arm link, its motor, gear friction, spring and end stops.
///
/// Angles are the joint's own (`θ1` from the forward axis, `θ2` relative to link 1, SPEC §6),
/// positive counter-clockwise, which is the direction the potentiometer count grows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkParams {
    /// Mass of the link with what it carries (motors, gripper), kg.
    pub mass_kg: f64,
    /// Joint axis to the centre of mass along the link, mm (`l_c`).
    pub com_mm: f64,
    /// Moment of inertia about the centre of mass, kg·m² (`I`).
    pub inertia_kg_m2: f64,
    /// The gear motor at the joint.
    pub motor: MotorParams,
    /// The motor rotor's inertia reflected through the gear, kg·m² (added to `M_ii`).
    pub rotor_inertia_kg_m2: f64,
    /// Breakaway friction with no load, N·m.
    pub breakaway_nm: f64,
    /// Breakaway friction per N·m of static load (gravity and spring) the gear holds: a
    /// high-ratio gear's mesh friction grows with the torque it carries.
    pub breakaway_per_load: f64,
    /// Kinetic (sliding) friction as a fraction of the breakaway, 0..=1.
    pub kinetic_ratio: f64,
    /// Spring stiffness, N·m/rad (the helical springs of thesis §2.2, as a torsion spring).
    pub spring_nm_per_rad: f64,
    /// Joint angle where the spring's torque is zero, rad (may lie beyond the end stops: a
    /// pre-tensioned spring).
    pub spring_rest_rad: f64,
    /// Lower end stop, rad.
    pub min_rad: f64,
    /// Upper end stop, rad.
    pub max_rad: f64,
    /// Which way +PWM turns the joint (and its potentiometer count).
    pub polarity: MotorPolarity,
}

/// One hobby servo as a first-order tracker of the angle its pulse commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HobbyServoParams {
    /// Time constant of the approach, s.
    pub time_constant_s: f64,
    /// Slew-rate limit, rad/s.
    pub max_rate_rad_s: f64,
}

/// The gripper's three hobby servos.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// Wrist pitch.
    pub pitch: HobbyServoParams,
    /// Wrist roll.
    pub roll: HobbyServoParams,
    /// Fingers.
    pub fingers: HobbyServoParams,
    /// Finger opening at the open pulse, rad (0 at the closed pulse).
    pub finger_open_rad: f64,
}

impl BodyParams {
    /// Velocity counts per wheel rad/s: the back-EMF `K·ω` through the armature divider into
    /// the ADC (eq 2.2). Wheel references and measurements are in these counts.
    pub fn emf_counts_per_rad_s(&self) -> f64 {
        self.wheels.motor.back_emf_v_s_per_rad * self.sensing.emf_counts_per_volt()
    }
}

impl SensingParams {
    /// ADC codes per volt at the converter's input.
    pub fn codes_per_volt(&self) -> f64 {
        1024.0 / self.adc_ref_v
    }

    /// Counts of the armature channel per volt of armature voltage.
    pub fn emf_counts_per_volt(&self) -> f64 {
        self.codes_per_volt() / self.armature_divider
    }

    /// Counts of the current channel per ampere.
    pub fn current_counts_per_amp(&self) -> f64 {
        self.codes_per_volt() * self.shunt_ohm * self.current_gain
    }
}

impl Default for BodyParams {
    /// The shipped `config/physics.toml`.
    fn default() -> Self {
        let worm_motor = MotorParams {
            back_emf_v_s_per_rad: 1.8,
            resistance_ohm: 8.0,
            viscous_nm_s_per_rad: 0.0058,
        };
        Self {
            timing: TimingParams {
                node_period_us: 1000,
                physics_step_us: 250,
                servo_frame_us: 40_000,
            },
            sensing: SensingParams {
                armature_divider: 6.0,
                bias_v: 2.5,
                adc_ref_v: 5.0,
                shunt_ohm: 0.01,
                current_gain: 48.0,
                filter_hz: 162.0,
            },
            platform: PlatformParams {
                mass_kg: 10.0,
                yaw_inertia_kg_m2: 0.3,
            },
            wheels: WheelParams {
                motor: worm_motor,
                inertia_kg_m2: 0.0123,
                kinetic_nm: 0.12,
                static_nm: 0.14,
            },
            links: [
                LinkParams {
                    mass_kg: 0.8,
                    com_mm: 200.0,
                    inertia_kg_m2: 0.008,
                    motor: MotorParams {
                        back_emf_v_s_per_rad: 3.7,
                        resistance_ohm: 1.5,
                        viscous_nm_s_per_rad: 0.05,
                    },
                    rotor_inertia_kg_m2: 0.3,
                    breakaway_nm: 2.177,
                    breakaway_per_load: 3.413,
                    kinetic_ratio: 0.95,
                    spring_nm_per_rad: 0.4204,
                    spring_rest_rad: 3.532,
                    min_rad: -0.9,
                    max_rad: 2.7,
                    polarity: MotorPolarity::Reversed,
                },
                LinkParams {
                    mass_kg: 0.5,
                    com_mm: 210.0,
                    inertia_kg_m2: 0.003,
                    motor: worm_motor,
                    rotor_inertia_kg_m2: 0.0123,
                    breakaway_nm: 0.8067,
                    breakaway_per_load: 0.1327,
                    kinetic_ratio: 0.95,
                    spring_nm_per_rad: 0.1344,
                    spring_rest_rad: -0.8628,
                    min_rad: -2.8,
                    max_rad: 0.2,
                    polarity: MotorPolarity::Reversed,
                },
            ],
            servos: ServoParams {
                pitch: HobbyServoParams {
                    time_constant_s: 0.15,
                    max_rate_rad_s: 5.2,
                },
                roll: HobbyServoParams {
                    time_constant_s: 0.15,
                    max_rate_rad_s: 5.2,
                },
                fingers: HobbyServoParams {
                    time_constant_s: 0.2,
                    max_rate_rad_s: 3.5,
                },
                finger_open_rad: 1.0,
            },
        }
    }
}
