//! Parameters of the control laws, with their units.

use serde::{Deserialize, Serialize};

/// Which collision-avoidance action is added to the desired control. With
/// the `clap` feature it is a `clap::ValueEnum`, under the same kebab-case
/// names as serde's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Avoidance {
    /// Gyroscopic force plus braking force, eqs (14)–(33).
    Gyroscopic,
    /// The artificial potential field baseline, eq (78).
    Apf,
    /// ORCA-3D's safe velocity, tracked by a feedback-linearised force
    /// (docs/model.md#orca).
    Orca,
    /// A control-barrier-function QP filter on u_d (docs/model.md#cbf).
    Cbf,
    /// No avoidance: u = g + u_d.
    None,
}

impl Avoidance {
    /// The name used in output files (summary.json, the tables, plot legends),
    /// the same as in scenario files and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Avoidance::Gyroscopic => "gyroscopic",
            Avoidance::Apf => "apf",
            Avoidance::Orca => "orca",
            Avoidance::Cbf => "cbf",
            Avoidance::None => "none",
        }
    }
}

/// When an obstacle within R is active for the gyroscopic law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// Eq (5) as printed: x'ᵀ n_ij ≥ 0, so at rest every obstacle within R
    /// is active.
    #[default]
    Printed,
    /// Only while the robot approaches it: x'ᵀ n_ij > 0. A robot at rest has
    /// none active, so a cluster at rest with nothing desired stays at rest
    /// (docs/model.md#approaching).
    Approaching,
}

impl Activation {
    /// The name used in scenario files.
    pub const fn name(self) -> &'static str {
        match self {
            Activation::Printed => "printed",
            Activation::Approaching => "approaching",
        }
    }
}

/// Which energy Ū_i enters γ_ij of eq (48).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BrakingEnergy {
    /// As printed, eq (45): Ū_i = U^d(t₀), the whole swarm's desired potential.
    Total,
    /// Robot i's own share U^d_i(t₀) of eq (12). Theorem 2 only needs
    /// E_i(t₀) ≤ K̄ + Ū_i, which this also satisfies; it brakes less hard.
    OwnShare,
}

/// Where the connectivity term's λ₂ and Fiedler vector come from. With the
/// `clap` feature it is a `clap::ValueEnum`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Lambda2Source {
    /// The sim's eigen-solve of the whole graph, published with the state
    /// (an oracle: global, exact).
    #[default]
    Exact,
    /// Each robot's decentralized estimator (docs/model.md#estimator): the
    /// law reads only its neighbourhood; U^d's braking energy Ū_i is the
    /// robot's own share (eq 12), whatever `braking_energy` says.
    Estimated,
}

impl Lambda2Source {
    /// The name used in scenario files, output files and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Lambda2Source::Exact => "exact",
            Lambda2Source::Estimated => "estimated",
        }
    }
}

/// Gains and geometry of the control law. All fields in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawParams {
    /// Robot mass m, kg (M = m·I for every model we ship). Not read from a
    /// scenario's `[law]` table: it comes from `[dynamics]`.
    #[serde(skip)]
    pub mass: f64,
    /// Control period dt, s: ORCA's force reaches its safe velocity in one
    /// period. Not a `[law]` key: it is the scenario's `dt`.
    #[serde(skip)]
    pub dt: f64,
    /// Rendezvous gain K_r of eq (77), N/m. Default 0.005.
    pub k_r: f64,
    /// Damping gain K_d of the desired control (−K_d x'), N·s/m. Default 0.4.
    pub k_d: f64,
    /// Whether the connectivity-maintenance term (75)–(76) is in u_d.
    pub connectivity: bool,
    /// Connectivity gain K_c (U_c = K_c coth(λ₂ − ε)), J. Default 0.01.
    pub k_c: f64,
    /// Communication radius R_s of eq (75), m; also the rendezvous
    /// neighbourhood N_i of eq (77). Default 6.
    pub comm_radius: f64,
    /// Edge-weight threshold Δ of eq (75) at distance R_s. Default 0.01.
    pub delta: f64,
    /// Lower bound ε of λ₂ in eq (76). Default 0.01.
    pub epsilon: f64,
    /// Sensing radius R of eq (5) and of the APF set S_i, m. Default 0.5.
    pub sensing_radius: f64,
    /// Gyroscopic gain K_g of eq (25), N. Default 0.1.
    pub k_g: f64,
    /// Velocity bound v_max used for K̄ = ½ m v_max² of eq (47), m/s. Default 1.
    pub v_max: f64,
    /// Choice of Ū_i in eq (48).
    pub braking_energy: BrakingEnergy,
    /// APF gain K_p of eq (78), N/m². Default 0.1.
    pub k_p: f64,
    /// Robot bounding-sphere radius, m. Obstacles are grown by it, so n_ij
    /// is the clearance between the robot's surface and the obstacle.
    pub robot_radius: f64,
    /// Relative size of the random perturbation ρ_i − u^t_i of eq (32)
    /// (dimensionless, times ‖u^t_i‖). Default 1e-3.
    pub perturbation: f64,
    /// ‖ψ_i‖ at or below `parallel_tol · ‖u^t_i‖` counts as zero in eq (32)
    /// (dimensionless). Default 1e-12.
    pub parallel_tol: f64,
    /// Floor of λ₂ − ε in eq (76) when discrete time pushes λ₂ below ε. Default 1e-3.
    pub lambda_floor: f64,
    /// Goal gain K_goal, N/m: a robot with a goal (the scenario's `goals`)
    /// adds −K_goal (x_i − goal_i) to u_d and ½ K_goal ‖x_i − goal_i‖² to
    /// U^d. Not in the paper, whose task is rendezvous. Default 0.
    #[serde(default)]
    pub k_goal: f64,
    /// Which obstacles the gyroscopic law treats as active (eq 5). Default
    /// `printed`.
    #[serde(default)]
    pub activation: Activation,
    /// ORCA's time horizon τ against other robots, s. Rule: R/(2 v_max), so a
    /// pair that could meet within τ is within R of each other. Default 0.25.
    #[serde(default = "defaults::orca_horizon")]
    pub orca_horizon: f64,
    /// ORCA's time horizon τ_o against static obstacles, s. Rule: R/v_max.
    /// Default 0.5.
    #[serde(default = "defaults::orca_obstacle_horizon")]
    pub orca_obstacle_horizon: f64,
    /// The CBF's pole p, s⁻¹ (ḧ + 2p ḣ + p² h ≥ 0). Rule: 2 v_max/R, so a
    /// pair closing at 2 v_max when first within R meets ḣ + p h ≥ 0.
    /// Default 4.
    #[serde(default = "defaults::cbf_pole")]
    pub cbf_pole: f64,
    /// The CBF's bound on the net force ‖u − g − C x' − D x'‖, N. Rule:
    /// 2 m p v_max, twice the most one barrier asks on its safe set.
    /// Default 8.
    #[serde(default = "defaults::cbf_force_max")]
    pub cbf_force_max: f64,
    /// Where λ₂ and the Fiedler vector come from. Default `exact`.
    #[serde(default)]
    pub lambda2: Lambda2Source,
    /// The estimator's κ = k₁/k₂ = k₃/k₂ (its λ̂₂ saturates at κ; accurate
    /// and fast for λ₂ in about [κ/5, κ/1.5]). Rule: 2–3 × the λ₂ where the
    /// barrier acts. Default 1.
    #[serde(default = "defaults::estimator_kappa")]
    pub estimator_kappa: f64,
    /// D, the weighted degree Σ_j a_ij up to which every robot takes the
    /// estimator's common step a = min(0.9/D, 0.08/κ); a denser robot takes
    /// its own, smaller one (`estimator::Gains::x_step`), which keeps the
    /// estimate stable whatever D is, but slower. Rule: the most neighbours
    /// a robot has within R_s where the estimate must be fast. Default 16.
    #[serde(default = "defaults::estimator_degree_bound")]
    pub estimator_degree_bound: f64,
    /// Estimator rounds before the desired control acts (the robots hold
    /// still, u_d = −K_d x', while it converges); with `estimator_rounds`
    /// = K per tick they take W/K ticks. Default 0.
    #[serde(default)]
    pub estimator_warmup: u32,
    /// Estimator rounds per control tick K: K − 1 exchanges of messages
    /// only, on the tick's positions, before the tick's command (which
    /// carries the K-th). Each costs a wake-up of every robot process and
    /// a share of the tick's deadline (docs/model.md, "Rounds per tick").
    /// Rule: 1 unless the estimate must keep up with a faster motion.
    /// Default 1.
    #[serde(default = "defaults::estimator_rounds")]
    pub estimator_rounds: u32,
    /// The relative error e the barrier allows for: it acts on λ̂₂/(1 + e),
    /// below the true λ₂ while |λ̂₂ − λ₂| ≤ e λ₂. Rule: the measured p95
    /// error (summary.json `lambda2.error`). Default 0.1.
    #[serde(default = "defaults::estimator_error_bound")]
    pub estimator_error_bound: f64,
}

mod defaults {
    pub fn orca_horizon() -> f64 {
        0.25
    }
    pub fn orca_obstacle_horizon() -> f64 {
        0.5
    }
    pub fn cbf_pole() -> f64 {
        4.0
    }
    pub fn cbf_force_max() -> f64 {
        8.0
    }
    pub fn estimator_kappa() -> f64 {
        1.0
    }
    pub fn estimator_degree_bound() -> f64 {
        16.0
    }
    pub fn estimator_error_bound() -> f64 {
        0.1
    }
    pub fn estimator_rounds() -> u32 {
        1
    }
}

impl Default for LawParams {
    fn default() -> Self {
        LawParams {
            mass: 1.0,
            dt: 0.01,
            k_r: 0.005,
            k_d: 0.4,
            connectivity: true,
            k_c: 0.01,
            comm_radius: 6.0,
            delta: 0.01,
            epsilon: 0.01,
            sensing_radius: 0.5,
            k_g: 0.1,
            v_max: 1.0,
            braking_energy: BrakingEnergy::Total,
            k_p: 0.1,
            robot_radius: 0.05,
            perturbation: 1e-3,
            parallel_tol: 1e-12,
            lambda_floor: 1e-3,
            k_goal: 0.0,
            activation: Activation::Printed,
            orca_horizon: defaults::orca_horizon(),
            orca_obstacle_horizon: defaults::orca_obstacle_horizon(),
            cbf_pole: defaults::cbf_pole(),
            cbf_force_max: defaults::cbf_force_max(),
            lambda2: Lambda2Source::Exact,
            estimator_kappa: defaults::estimator_kappa(),
            estimator_degree_bound: defaults::estimator_degree_bound(),
            estimator_warmup: 0,
            estimator_rounds: defaults::estimator_rounds(),
            estimator_error_bound: defaults::estimator_error_bound(),
        }
    }
}

impl LawParams {
    /// Whether the law runs on the robots' decentralized estimate of λ₂:
    /// connectivity maintenance on, with `lambda2 = estimated`.
    pub fn uses_estimator(&self) -> bool {
        self.connectivity && self.lambda2 == Lambda2Source::Estimated
    }

    /// The extra estimator rounds each tick takes before its command: K − 1
    /// with the estimator, else 0.
    pub fn extra_rounds(&self) -> u32 {
        if self.uses_estimator() {
            self.estimator_rounds.saturating_sub(1)
        } else {
            0
        }
    }

    /// ν² of eq (75), from exp(−R_s²/(2ν²)) = Δ, m².
    pub fn nu2(&self) -> f64 {
        self.comm_radius * self.comm_radius / (2.0 * (1.0 / self.delta).ln())
    }

    /// K̄ = ½ m v_max² of eq (47), J.
    pub fn k_bar(&self) -> f64 {
        0.5 * self.mass * self.v_max * self.v_max
    }

    /// R₀ = 0.1 R of eq (78), m.
    pub fn r0(&self) -> f64 {
        0.1 * self.sensing_radius
    }
}
