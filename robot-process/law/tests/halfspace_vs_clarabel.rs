//! Cross-checks `halfspace::Solver` against clarabel, an interior-point
//! QP/SOCP solver that shares no code or method with it, on seeded random
//! problems in 3 variables:
//!
//!   min ½‖w − w_pref‖²  s.t.  n̂_k·w ≥ c_k (k = 1..m, m ≤ 30),  ‖w‖ ≤ R,
//!
//! the half-spaces as a nonnegative cone and the ball as a second-order cone.
//!
//! * clarabel Solved ⇒ ours is feasible and at clarabel's point, within the
//!   bound clarabel's own termination tolerance gives (see [`point_bound`]);
//! * clarabel PrimalInfeasible ⇒ ours says infeasible, and its point is the
//!   one of the ball whose largest violation is least: checked against
//!   clarabel's optimum of min s s.t. n̂_k·w + s ≥ c_k, ‖w‖ ≤ R;
//! * independently of clarabel, every point ours calls feasible satisfies
//!   each half-space to 1e-9 and the ball.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverError, SolverStatus, SupportedConeT};
use glam::DVec3;
use gyroswarm_law::halfspace::{HalfSpace, Solver};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// clarabel's duality-gap (absolute and relative) and feasibility
/// tolerances, tightened from its default 1e-8: the tightest it reaches on
/// most of these problems. Where it stops at AlmostSolved we solve again at
/// [`LOOSE_TOL`], and the bound follows the tolerance it met.
const TIGHT_TOL: f64 = 1e-12;
/// The second try's tolerance.
const LOOSE_TOL: f64 = 1e-10;
/// How far outside a half-space or the ball a point we call feasible may be.
const FEAS_TOL: f64 = 1e-9;

fn unit(rng: &mut ChaCha8Rng) -> DVec3 {
    loop {
        let v = in_cube(rng);
        let l2 = v.length_squared();
        if l2 > 1e-4 && l2 <= 1.0 {
            return v / l2.sqrt();
        }
    }
}

fn in_cube(rng: &mut ChaCha8Rng) -> DVec3 {
    DVec3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
}

fn in_ball(rng: &mut ChaCha8Rng) -> DVec3 {
    loop {
        let v = in_cube(rng);
        if v.length_squared() <= 1.0 {
            return v;
        }
    }
}

struct Problem {
    planes: Vec<HalfSpace>,
    radius: f64,
    preferred: DVec3,
}

/// Two kinds, half each: *anchored* (every half-space contains an anchor
/// point of the ball, so the problem is feasible; the preferred point is
/// near the anchor or far from it) and *free-floating* (boundary points
/// anywhere in a ball of up to R: mostly infeasible for many half-spaces).
fn problem(rng: &mut ChaCha8Rng) -> Problem {
    let radius = rng.random_range(0.5..5.0);
    let m = rng.random_range(1..=30usize);
    let planes = if rng.random_bool(0.5) {
        let anchor = 0.9 * radius * in_ball(rng);
        let depth = rng.random_range(0.0..1.0) * radius;
        (0..m)
            .map(|_| {
                let normal = unit(rng);
                HalfSpace {
                    point: anchor - rng.random_range(0.0..1.0) * depth * normal,
                    normal,
                }
            })
            .collect()
    } else {
        let spread = rng.random_range(0.0..1.0) * radius;
        (0..m)
            .map(|_| HalfSpace {
                point: spread * in_ball(rng),
                normal: unit(rng),
            })
            .collect()
    };
    let preferred = rng.random_range(0.0..2.0) * radius * in_ball(rng);
    Problem {
        planes,
        radius,
        preferred,
    }
}

struct Clarabel {
    status: SolverStatus,
    x: Vec<f64>,
    obj: f64,
}

/// min ½xᵀPx + qᵀx s.t. A x + s = b, s ∈ ℝ₊^m × SOC(4), in the variables
/// (w, extra…), with `rows` the m half-space rows n̂_k·(w, …) ≥ c_k and
/// `ball` the ‖w‖ ≤ R cone on the first three variables.
fn clarabel(
    p_diag: &[f64],
    q: &[f64],
    rows: &[(Vec<f64>, f64)],
    radius: f64,
    tol: f64,
) -> Result<Clarabel, SolverError> {
    let n = q.len();
    let p = CscMatrix::new(
        n,
        n,
        (0..=n).map(|j| j.min(p_diag.len())).collect(),
        (0..p_diag.len()).collect(),
        p_diag.to_vec(),
    );
    // n̂·w ≥ c  ⇔  −n̂·w + s = −c, s ≥ 0
    let mut a: Vec<Vec<f64>> = rows.iter().map(|(r, _)| r.iter().map(|v| -v).collect()).collect();
    let mut b: Vec<f64> = rows.iter().map(|(_, c)| -c).collect();
    // (R, w) ∈ SOC(4)  ⇔  s = (R, w) ⇔  [0; −I] w + s = [R; 0]
    for i in 0..4 {
        let mut row = vec![0.0; n];
        if i > 0 {
            row[i - 1] = -1.0;
        }
        a.push(row);
        b.push(if i == 0 { radius } else { 0.0 });
    }
    let a = CscMatrix::from(&a);
    let cones = [
        SupportedConeT::NonnegativeConeT(rows.len()),
        SupportedConeT::SecondOrderConeT(4),
    ];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: tol,
        tol_gap_rel: tol,
        tol_feas: tol,
        ..DefaultSettings::default()
    };
    let mut s = DefaultSolver::new(&p, q, &a, &b, &cones, settings)?;
    s.solve();
    Ok(Clarabel {
        status: s.solution.status,
        x: s.solution.x.clone(),
        obj: s.solution.obj_val,
    })
}

/// clarabel at `TIGHT_TOL`, and if that only gets AlmostSolved, at
/// `LOOSE_TOL`; with the tolerance met.
fn clarabel_retry(
    p_diag: &[f64],
    q: &[f64],
    rows: &[(Vec<f64>, f64)],
    radius: f64,
) -> Result<(Clarabel, f64), SolverError> {
    let c = clarabel(p_diag, q, rows, radius, TIGHT_TOL)?;
    Ok(if c.status == SolverStatus::AlmostSolved {
        (clarabel(p_diag, q, rows, radius, LOOSE_TOL)?, LOOSE_TOL)
    } else {
        (c, TIGHT_TOL)
    })
}

/// The projection problem.
fn clarabel_projection(pr: &Problem) -> Result<(Clarabel, f64), SolverError> {
    let rows: Vec<(Vec<f64>, f64)> = pr
        .planes
        .iter()
        .map(|h| (h.normal.to_array().to_vec(), h.normal.dot(h.point)))
        .collect();
    // ½‖w − p‖² = ½wᵀw − pᵀw + const
    clarabel_retry(&[1.0; 3], &(-pr.preferred).to_array(), &rows, pr.radius)
}

/// min s s.t. n̂_k·w + s ≥ c_k, ‖w‖ ≤ R: the least largest violation.
fn clarabel_least_violation(pr: &Problem) -> Result<(Clarabel, f64), SolverError> {
    let rows: Vec<(Vec<f64>, f64)> = pr
        .planes
        .iter()
        .map(|h| {
            let mut r = h.normal.to_array().to_vec();
            r.push(1.0);
            (r, h.normal.dot(h.point))
        })
        .collect();
    clarabel_retry(&[], &[0.0, 0.0, 0.0, 1.0], &rows, pr.radius)
}

/// How far clarabel's Solved point may be from the exact projection w*.
///
/// f(w) = ½‖w − w_pref‖² is 1-strongly convex and w* minimises it over the
/// convex feasible set, so for every feasible w, ½‖w − w*‖² ≤ f(w) − f(w*),
/// and f(x) − f(w*) ≤ primal − dual cost = clarabel's gap. clarabel stops at
/// gap_abs < tol or gap_abs < tol·max(1, |cost|), with |cost| =
/// |½‖x‖² − w_pref·x| ≤ ½R² + ‖w_pref‖R: so ‖x − w*‖ ≤ √(2 tol
/// max(1, ½R² + ‖w_pref‖R)). x is feasible only to clarabel's relative
/// residual tol (scaled by 1 + ‖b‖ + ‖x‖ + ‖s‖); that term is added at face
/// value (it is ≤ 1e-8 here, two orders below the first).
fn point_bound(pr: &Problem, tol: f64) -> f64 {
    let r = pr.radius;
    let p = pr.preferred.length();
    let cost_scale = (0.5 * r * r + p * r).max(1.0);
    (2.0 * tol * cost_scale).sqrt() + tol * (1.0 + b_norm(pr) + 3.0 * r)
}

/// ‖b‖ of clarabel's A x + s = b: the c_k and R.
fn b_norm(pr: &Problem) -> f64 {
    (pr.planes.iter().map(|h| h.normal.dot(h.point).powi(2)).sum::<f64>() + pr.radius * pr.radius).sqrt()
}

/// How far clarabel's optimal value s of the least-violation problem (a
/// linear objective) may be from the exact one: the gap, < tol·max(1, |s|),
/// bounds it for a feasible point, and clarabel's point is feasible to its
/// relative residual tol·(1 + ‖b‖ + ‖x‖ + ‖s‖), added at face value.
fn value_bound(pr: &Problem, s: f64, tol: f64) -> f64 {
    tol * (s.abs().max(1.0) + 1.0 + b_norm(pr) + 2.0 * pr.radius + 2.0 * s.abs())
}

fn max_violation(pr: &Problem, w: DVec3) -> f64 {
    pr.planes
        .iter()
        .map(|h| h.violation(w))
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn solver_matches_clarabel() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_c1a8);
    let mut solver = Solver::with_capacity(30);
    let (mut free, mut active, mut ball_active, mut infeasible) = (0, 0, 0, 0);
    let (mut loose, mut skipped, mut worst_ratio) = (0, 0, 0.0f64);
    let mut worst_lp4 = 0.0f64;
    const CASES: usize = 5000;
    for case in 0..CASES {
        let pr = problem(&mut rng);
        solver.clear();
        for h in &pr.planes {
            solver.push(*h);
        }
        let ours = solver.solve(pr.radius, pr.preferred);
        let ctx = || {
            format!(
                "case {case}: R {} pref {:?} planes {:?}",
                pr.radius, pr.preferred, pr.planes
            )
        };

        // independent of clarabel: a point called feasible is feasible
        if ours.feasible {
            assert!(max_violation(&pr, ours.point) <= FEAS_TOL, "{}: {ours:?}", ctx());
            assert!(ours.point.length() <= pr.radius + FEAS_TOL, "{}: {ours:?}", ctx());
        }

        let (c, tol) = clarabel_projection(&pr).unwrap();
        match c.status {
            SolverStatus::Solved => {
                assert!(ours.feasible, "clarabel solved it, ours says infeasible: {}", ctx());
                let x = DVec3::new(c.x[0], c.x[1], c.x[2]);
                let bound = point_bound(&pr, tol);
                let err = (x - ours.point).length();
                assert!(
                    err <= bound,
                    "{}: ours {:?} clarabel {x:?} |Δ| {err:e} > {bound:e}",
                    ctx(),
                    ours.point
                );
                worst_ratio = worst_ratio.max(err / bound);
                if tol > TIGHT_TOL {
                    loose += 1;
                }
                if ours.point == pr.preferred {
                    free += 1;
                } else {
                    active += 1;
                    if (ours.point.length() - pr.radius).abs() <= FEAS_TOL {
                        ball_active += 1;
                    }
                }
            }
            SolverStatus::PrimalInfeasible => {
                assert!(!ours.feasible, "clarabel: infeasible, ours: {ours:?}; {}", ctx());
                infeasible += 1;
                // ours is the least-worst point of the ball: its largest
                // violation is clarabel's optimal s (an LP in (w, s) with a
                // cone: the gap bounds the optimal value's error directly)
                assert!(ours.point.length() <= pr.radius + FEAS_TOL, "{}: {ours:?}", ctx());
                let (lv, lv_tol) = clarabel_least_violation(&pr).unwrap();
                assert_eq!(lv.status, SolverStatus::Solved, "{}", ctx());
                let ours_worst = max_violation(&pr, ours.point);
                let bound = value_bound(&pr, lv.obj, lv_tol);
                let diff = ours_worst - lv.obj;
                assert!(
                    diff.abs() <= bound,
                    "{}: ours {ours:?} worst violation {ours_worst} vs clarabel's least {} (bound {bound:e})",
                    ctx(),
                    lv.obj
                );
                worst_lp4 = worst_lp4.max(diff.abs() / bound);
            }
            // a problem at the edge of feasibility (none in these seeds so far)
            other => {
                eprintln!("case {case}: clarabel {other:?}, ours feasible: {}", ours.feasible);
                skipped += 1;
            }
        }
    }
    eprintln!(
        "halfspace vs clarabel, {CASES} cases: feasible with no active constraint {free}, \
         feasible with active constraints {active} (the ball among them {ball_active}), \
         infeasible {infeasible}, clarabel neither solved nor infeasible {skipped}; \
         {loose} solved only at tol {LOOSE_TOL:e}; worst |Δ|/bound {worst_ratio:.3}; \
         worst least-violation |Δ|/bound {worst_lp4:.3}"
    );
    assert!(free >= 20, "too few unconstrained cases: {free}");
    assert!(active >= CASES / 5, "too few cases with active constraints: {active}");
    assert!(ball_active >= 20, "too few with the ball active: {ball_active}");
    assert!(infeasible >= CASES / 10, "too few infeasible cases: {infeasible}");
    assert!(skipped <= CASES / 100, "clarabel failed on too many: {skipped}");
}
