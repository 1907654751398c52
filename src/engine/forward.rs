//! Forward solver: the exact T-periodic state of inviscid 1D flow in an
//! elastic tube, used as ground truth (CGS units: cm, s, g).
//!
//! Model: `S_t + q_x = 0`, `q_t + (q²/S + 2·alpha·√S)_x = 0`, `c² = alpha/√S`.
//!
//! Harmonic balance + shooting in x: at fixed x a periodic history is held as
//! its values at N equally spaced time nodes (a trigonometric interpolant) and
//! differentiated spectrally, which turns the PDE into the ODE in x
//! `q_x = −S_t`, `S_x = (2u·S_t − q_t)/(c² − u²)`, well posed while |u| < c and
//! marched with RK4. Newton's method picks the inlet area history so that its
//! mean is prescribed and the outlet obeys
//! `W_minus − mean W_minus = −R·(W_plus − mean W_plus)` at every node, with
//! `W_plus = u − 4c` (carried along u + c) and `W_minus = u + 4c` (along u − c).
//!
//! Exact up to the RK4 error O(dx⁴), the loss of (weak, nonlinearly generated)
//! harmonics above N/2, and the Newton tolerance. The inflow is limited to N/4
//! harmonics; for sampled waveforms the truth is the band-limited curve
//! reported by `inlet_flow`.

use nalgebra::{Complex, DMatrix, DVector, Dyn, LU};
use std::f64::consts::{PI, TAU};

pub const DEFAULT_TIME_NODES: usize = 64;
pub const DEFAULT_DX_CM: f64 = 0.025;
/// On max |residual| / c̄; the round-off floor is about 1e-15.
const NEWTON_TOLERANCE: f64 = 1e-12;
const MAX_NEWTON_ITERATIONS: usize = 40;
const MAX_TIME_NODES: usize = 4096;
/// Caps (x nodes) × N so a tiny dx cannot exhaust memory (~270 MB stored).
const MAX_STORED_VALUES: usize = 1 << 23;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ForwardError {
    #[error("alpha must be positive and finite, got {0}")]
    InvalidAlpha(f64),
    #[error("heart rate must be positive and finite, got {0}")]
    InvalidHeartRate(f64),
    #[error("inlet mean area must be positive and finite, got {0}")]
    InvalidArea(f64),
    #[error("tube length must be positive and finite, got {0}")]
    InvalidLength(f64),
    #[error("dx must be positive and finite, got {0}")]
    InvalidDx(f64),
    #[error("reflection must lie in [0, 1), got {0}")]
    InvalidReflection(f64),
    #[error("time nodes must be even and in 8..={MAX_TIME_NODES}, got {0}")]
    InvalidTimeNodes(usize),
    #[error("invalid inflow: {0}")]
    InvalidInflow(&'static str),
    #[error("{given} inflow harmonics given, at most N/4 = {max} allowed")]
    TooManyHarmonics { given: usize, max: usize },
    #[error("{steps} x-steps with {time_nodes} time nodes is too large")]
    ProblemTooLarge { steps: f64, time_nodes: usize },
    #[error("position {0} cm is outside the tube")]
    PositionOutsideTube(f64),
    #[error("phase {0} is not in [0, 1)")]
    InvalidPhase(f64),
    /// The x-march is ill posed once |u| >= c.
    #[error("flow became sonic at x = {x_cm} cm, t = {t_s} s")]
    Sonic { x_cm: f64, t_s: f64 },
    #[error("area became non-positive at x = {x_cm} cm, t = {t_s} s")]
    NonPositiveArea { x_cm: f64, t_s: f64 },
    #[error("Newton Jacobian is singular")]
    SingularJacobian,
    #[error("Newton did not converge: {iterations} iterations, residual {residual:e}")]
    NoConvergence { iterations: usize, residual: f64 },
}

use ForwardError as E;

fn require(ok: bool, err: ForwardError) -> Result<(), ForwardError> {
    if ok { Ok(()) } else { Err(err) }
}

fn positive_finite(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

/// Prescribed inflow q(t, 0) over one period.
#[derive(Debug, Clone, PartialEq)]
pub enum Inflow {
    /// `Q = mean + Σ_k a_k cos(kωt) + b_k sin(kωt)`, k = 1, 2, ... in order.
    Harmonic {
        mean_cm3_s: f64,
        cos_sin: Vec<(f64, f64)>,
    },
    /// One period of a measured waveform: strictly increasing times (any
    /// spacing) spanning less than a period. Resampled to the time nodes by
    /// periodic linear interpolation, then low-passed to N/4 harmonics; that
    /// band-limited curve is what the solver imposes.
    Samples { t_s: Vec<f64>, flow_cm3_s: Vec<f64> },
}

/// The inflow actually imposed: a finite Fourier series.
#[derive(Debug, Clone, PartialEq)]
pub struct BandLimitedInflow {
    pub period_s: f64,
    pub mean_cm3_s: f64,
    pub cos_sin: Vec<(f64, f64)>,
}

impl BandLimitedInflow {
    pub fn inlet_flow(&self, t_s: f64) -> f64 {
        let w = TAU / self.period_s * t_s;
        (1..)
            .zip(&self.cos_sin)
            .fold(self.mean_cm3_s, |acc, (k, &(a, b))| {
                acc + a * (f64::from(k) * w).cos() + b * (f64::from(k) * w).sin()
            })
    }
}

impl Inflow {
    /// The effective inflow for a period and node count. The period is
    /// needed even for `Harmonic`, hence not a bare `inlet_flow(t)` here.
    pub fn band_limited(&self, period_s: f64, time_nodes: usize) -> Result<BandLimitedInflow, E> {
        require(
            positive_finite(period_s),
            E::InvalidHeartRate(60.0 / period_s),
        )?;
        let n = time_nodes;
        let ok_n = (8..=MAX_TIME_NODES).contains(&n) && n.is_multiple_of(2);
        require(ok_n, E::InvalidTimeNodes(n))?;
        let max = n / 4;
        match self {
            Inflow::Harmonic {
                mean_cm3_s,
                cos_sin,
            } => {
                let finite = cos_sin.iter().all(|(a, b)| a.is_finite() && b.is_finite());
                require(
                    finite && mean_cm3_s.is_finite(),
                    E::InvalidInflow("non-finite value"),
                )?;
                let given = cos_sin.len();
                require(given <= max, E::TooManyHarmonics { given, max })?;
                let (mean_cm3_s, cos_sin) = (*mean_cm3_s, cos_sin.clone());
                Ok(BandLimitedInflow {
                    period_s,
                    mean_cm3_s,
                    cos_sin,
                })
            }
            Inflow::Samples { t_s, flow_cm3_s } => {
                let nodal = resample_periodic(t_s, flow_cm3_s, period_s, n)?;
                let dft = |k: usize, j: usize, v: f64| {
                    let p = TAU * ((k * j) % n) as f64 / n as f64;
                    Complex::new(v * p.cos(), v * p.sin())
                };
                let cos_sin = (1..=max)
                    .map(|k| {
                        (0..n)
                            .zip(&nodal)
                            .map(|(j, &v)| dft(k, j, v))
                            .sum::<Complex<f64>>()
                    })
                    .map(|z| (2.0 * z.re / n as f64, 2.0 * z.im / n as f64))
                    .collect();
                let mean_cm3_s = nodal.iter().sum::<f64>() / n as f64;
                Ok(BandLimitedInflow {
                    period_s,
                    mean_cm3_s,
                    cos_sin,
                })
            }
        }
    }
}

fn resample_periodic(t: &[f64], f: &[f64], period: f64, n: usize) -> Result<Vec<f64>, E> {
    require(
        t.len() == f.len(),
        E::InvalidInflow("sample lengths differ"),
    )?;
    let finite = t.len() >= 2 && t.iter().chain(f).all(|v| v.is_finite());
    require(finite, E::InvalidInflow("need at least two finite samples"))?;
    let increasing = t.windows(2).all(|w| w[1] > w[0]);
    require(
        increasing,
        E::InvalidInflow("times not strictly increasing"),
    )?;
    let (t0, tl, last) = (t[0], t[t.len() - 1], t.len() - 1);
    require(
        tl - t0 < period,
        E::InvalidInflow("samples span a period or more"),
    )?;
    Ok((0..n)
        .map(|j| {
            let tau = t0 + (j as f64 * period / n as f64 - t0).rem_euclid(period);
            // t[0] <= tau, so i >= 1; i == len is the wrap-around interval.
            let i = t.partition_point(|&ti| ti <= tau).max(1);
            let (ta, fa, tb, fb) = match i > last {
                true => (tl, f[last], t0 + period, f[0]),
                false => (t[i - 1], f[i - 1], t[i], f[i]),
            };
            fa + (fb - fa) * (tau - ta) / (tb - ta)
        })
        .collect())
}

#[derive(Debug, Clone, PartialEq)]
pub struct ForwardSpec {
    /// Tube-law constant, cm³/s² (`c² = alpha/√S`).
    pub alpha: f64,
    pub heart_rate_bpm: f64,
    pub inlet_mean_area_cm2: f64,
    pub tube_length_cm: f64,
    /// Outlet reflection coefficient R in [0, 1); 0 is non-reflecting.
    pub reflection: f64,
    pub inflow: Inflow,
    /// N: even, >= 8.
    pub time_nodes: usize,
    /// Requested RK4 step; the step used is L / ceil(L / dx_cm).
    pub dx_cm: f64,
}

impl ForwardSpec {
    /// Tube constant giving wave speed `c_cm_s` at area `area_cm2`.
    pub fn wave_speed_alpha(c_cm_s: f64, area_cm2: f64) -> f64 {
        c_cm_s * c_cm_s * area_cm2.sqrt()
    }

    pub fn period_s(&self) -> f64 {
        60.0 / self.heart_rate_bpm
    }

    /// The inflow `solve` would impose (band-limited for `Samples`).
    pub fn inlet_flow(&self, t_s: f64) -> Result<f64, E> {
        Ok(self.validate()?.inlet_flow(t_s))
    }

    fn validate(&self) -> Result<BandLimitedInflow, E> {
        require(positive_finite(self.alpha), E::InvalidAlpha(self.alpha))?;
        require(
            positive_finite(self.heart_rate_bpm),
            E::InvalidHeartRate(self.heart_rate_bpm),
        )?;
        let area = self.inlet_mean_area_cm2;
        require(positive_finite(area), E::InvalidArea(area))?;
        require(
            positive_finite(self.tube_length_cm),
            E::InvalidLength(self.tube_length_cm),
        )?;
        require(positive_finite(self.dx_cm), E::InvalidDx(self.dx_cm))?;
        let r = self.reflection;
        require((0.0..1.0).contains(&r), E::InvalidReflection(r))?;
        self.inflow.band_limited(self.period_s(), self.time_nodes)
    }
}

/// Work buffers: [padded copy, S_t, q_t] and the RK4 stages.
struct Scratch {
    d: [Vec<f64>; 3],
    k: [Vec<f64>; 4],
    yt: Vec<f64>,
}

/// The x-marching problem. State y = [S(t_0..t_{N−1}), q(t_0..t_{N−1})].
struct Shooter {
    n: usize,
    alpha: f64,
    period: f64,
    reflection: f64,
    mean_area: f64,
    c_mean: f64,
    dx: f64,
    steps: usize,
    /// ω·d_m, m = 1..N/2−1, of the circulant, skew-symmetric Fourier
    /// differentiation matrix D_jk = d_{j−k}, d_m = ½(−1)^m cot(mπ/N).
    dcoef: Vec<f64>,
    q_in: Vec<f64>,
}

impl Shooter {
    fn scratch(&self) -> Scratch {
        let v = || vec![0.0; 2 * self.n];
        Scratch {
            d: [v(), v(), v()],
            k: [v(), v(), v(), v()],
            yt: v(),
        }
    }

    /// Spectral time derivative; d_{N−m} = −d_m and d_{N/2} = 0 halve the
    /// work of a plain matrix product.
    fn ddt(&self, v: &[f64], ext: &mut [f64], out: &mut [f64]) {
        let (n, h) = (self.n, self.n / 2);
        for (i, e) in ext.iter_mut().enumerate() {
            *e = v[(i + n - h) % n];
        }
        out[..n].fill(0.0);
        for (m, &d) in (1..).zip(&self.dcoef) {
            let pairs = ext[h - m..h - m + n].iter().zip(&ext[h + m..h + m + n]);
            for (o, (a, b)) in out.iter_mut().zip(pairs) {
                *o += d * (a - b);
            }
        }
    }

    fn rhs(&self, x: f64, y: &[f64], dy: &mut [f64], d: &mut [Vec<f64>; 3]) -> Result<(), E> {
        let n = self.n;
        let [ext, st, qt] = d;
        let (s, q) = y.split_at(n);
        self.ddt(s, ext, st);
        self.ddt(q, ext, qt);
        let (ds, dq) = dy.split_at_mut(n);
        let nodal = s.iter().zip(q).zip(st.iter().zip(qt.iter()));
        for (j, (((&s, &q), (&st, &qt)), (ds, dq))) in nodal.zip(ds.iter_mut().zip(dq)).enumerate()
        {
            let t_s = j as f64 * self.period / n as f64;
            require(s > 0.0, E::NonPositiveArea { x_cm: x, t_s })?;
            let u = q / s;
            let den = self.alpha / s.sqrt() - u * u;
            require(den > 0.0, E::Sonic { x_cm: x, t_s })?;
            *ds = (2.0 * u * st - qt) / den;
            *dq = -st;
        }
        Ok(())
    }

    /// RK4 from x = 0 to L; returns the outlet state. With `store`, appends
    /// [S, q, S_x, q_x] at every x node.
    fn march(
        &self,
        s0: &[f64],
        w: &mut Scratch,
        mut store: Option<&mut Vec<f64>>,
    ) -> Result<Vec<f64>, E> {
        let Scratch {
            d,
            k: [k1, k2, k3, k4],
            yt,
        } = w;
        let mut y = [s0, &self.q_in].concat();
        let h = self.dx;
        let stage = |out: &mut Vec<f64>, y: &[f64], a: f64, k: &[f64]| {
            out.iter_mut()
                .zip(y.iter().zip(k))
                .for_each(|(o, (y, k))| *o = y + a * k);
        };
        for i in 0..=self.steps {
            let x = i as f64 * h;
            self.rhs(x, &y, k1, d)?;
            if let Some(st) = store.as_deref_mut() {
                st.extend_from_slice(&y);
                st.extend_from_slice(k1);
            }
            if i == self.steps {
                break;
            }
            stage(yt, &y, 0.5 * h, k1);
            self.rhs(x + 0.5 * h, yt, k2, d)?;
            stage(yt, &y, 0.5 * h, k2);
            self.rhs(x + 0.5 * h, yt, k3, d)?;
            stage(yt, &y, h, k3);
            self.rhs(x + h, yt, k4, d)?;
            let ks = k1.iter().zip(k2.iter()).zip(k3.iter().zip(k4.iter()));
            for (y, ((a, b), (c, e))) in y.iter_mut().zip(ks) {
                *y += h / 6.0 * (a + 2.0 * (b + c) + e);
            }
        }
        Ok(y)
    }

    /// Newton residual (cm/s) and its max-norm over c̄. Row 0 is the mean
    /// area condition, replacing one outlet row (those sum to zero).
    fn evaluate(&self, s0: &[f64], w: &mut Scratch) -> Result<(DVector<f64>, f64), E> {
        let y = self.march(s0, w, None)?;
        let (n, (s, q)) = (self.n as f64, y.split_at(self.n));
        let invariant = |sign: f64| -> Vec<f64> {
            let w: Vec<f64> = s
                .iter()
                .zip(q)
                .map(|(&s, &q)| q / s + sign * 4.0 * (self.alpha / s.sqrt()).sqrt())
                .collect();
            let mean = w.iter().sum::<f64>() / n;
            w.iter().map(|v| v - mean).collect()
        };
        let (w_plus, w_minus) = (invariant(-1.0), invariant(1.0));
        let mut r = DVector::from_iterator(
            self.n,
            w_minus
                .iter()
                .zip(&w_plus)
                .map(|(m, p)| m + self.reflection * p),
        );
        r[0] = self.c_mean * (s0.iter().sum::<f64>() / n / self.mean_area - 1.0);
        let norm = r.amax() / self.c_mean;
        Ok((r, norm))
    }

    /// Forward-difference Jacobian with respect to S(t_j, 0), LU-factored.
    fn jacobian(
        &self,
        s0: &[f64],
        r0: &DVector<f64>,
        w: &mut Scratch,
    ) -> Result<LU<f64, Dyn, Dyn>, E> {
        let h = 1e-7 * self.mean_area;
        let mut a = DMatrix::zeros(self.n, self.n);
        let mut sp = s0.to_vec();
        for j in 0..self.n {
            sp[j] = s0[j] + h;
            let (rp, _) = self.evaluate(&sp, w)?;
            sp[j] = s0[j];
            a.set_column(j, &((rp - r0) / h));
        }
        let lu = a.lu();
        require(lu.is_invertible(), E::SingularJacobian)?;
        Ok(lu)
    }

    /// Linear theory about the uniform mean state: per harmonic a forward
    /// wave and a backward one fed by reflection at the outlet.
    fn linear_guess(&self, inflow: &BandLimitedInflow) -> Vec<f64> {
        let (c, l) = (self.c_mean, self.dx * self.steps as f64);
        let u = inflow.mean_cm3_s / self.mean_area;
        let mut s0 = vec![self.mean_area; self.n];
        for (k, &(a, b)) in (1..).zip(&inflow.cos_sin) {
            let wk = f64::from(k) * TAU / self.period;
            // Backward/forward inlet amplitude ratio from S_b(L) = R·S_f(L).
            let e = self.reflection * Complex::from_polar(1.0, -(wk / (u + c) - wk / (u - c)) * l);
            let forward = Complex::new(a, -b) / ((u + c) + (u - c) * e);
            let total = forward * (1.0 + e);
            for (j, s) in s0.iter_mut().enumerate() {
                *s += (total
                    * Complex::from_polar(1.0, wk * j as f64 * self.period / self.n as f64))
                .re;
            }
        }
        s0
    }
}

/// The converged periodic state on the x grid.
#[derive(Debug, Clone)]
pub struct ForwardSolution {
    n: usize,
    period: f64,
    alpha: f64,
    length: f64,
    dx: f64,
    steps: usize,
    inflow: BandLimitedInflow,
    /// Per x node: [S(t_j), q(t_j), S_x(t_j), q_x(t_j)], each N long.
    nodes: Vec<f64>,
    iterations: usize,
    jacobians: usize,
    residual: f64,
}

/// Solve for the exact periodic state described by `spec`.
pub fn solve(spec: &ForwardSpec) -> Result<ForwardSolution, E> {
    let inflow = spec.validate()?;
    let (n, length, period) = (spec.time_nodes, spec.tube_length_cm, spec.period_s());
    // Slack so that an L/dx which is an integer up to rounding is kept.
    let steps = (length / spec.dx_cm * (1.0 - 1e-12)).ceil().max(1.0);
    let too_large = E::ProblemTooLarge {
        steps,
        time_nodes: n,
    };
    require(steps < (MAX_STORED_VALUES / n) as f64, too_large)?;
    let steps = steps as usize;
    let c_mean = (spec.alpha / spec.inlet_mean_area_cm2.sqrt()).sqrt();
    let mean_u = inflow.mean_cm3_s / spec.inlet_mean_area_cm2;
    require(
        mean_u.abs() < c_mean,
        E::Sonic {
            x_cm: 0.0,
            t_s: 0.0,
        },
    )?;
    let nf = n as f64;
    let shooter = Shooter {
        n,
        alpha: spec.alpha,
        period,
        reflection: spec.reflection,
        mean_area: spec.inlet_mean_area_cm2,
        c_mean,
        dx: length / steps as f64,
        steps,
        dcoef: (1..n / 2)
            .map(|m| TAU / period * 0.5 * (-1.0_f64).powi(m as i32) / (m as f64 * PI / nf).tan())
            .collect(),
        q_in: (0..n)
            .map(|j| inflow.inlet_flow(j as f64 * period / nf))
            .collect(),
    };
    let mut w = shooter.scratch();
    let mut s0 = shooter.linear_guess(&inflow);
    let (mut r, mut norm) = shooter.evaluate(&s0, &mut w)?;
    let (mut lu, mut iterations, mut jacobians) = (None, 0, 0);
    while norm > NEWTON_TOLERANCE {
        let no_convergence = E::NoConvergence {
            iterations,
            residual: norm,
        };
        require(iterations < MAX_NEWTON_ITERATIONS, no_convergence.clone())?;
        let fresh = lu.is_none();
        let jac = match lu.take() {
            Some(jac) => jac,
            None => {
                jacobians += 1;
                shooter.jacobian(&s0, &r, &mut w)?
            }
        };
        let step = jac.solve(&r).ok_or(E::SingularJacobian)?;
        // Backtrack only with a fresh Jacobian; a stale one is refreshed instead.
        let mut lambda = 1.0;
        let accepted = loop {
            let trial: Vec<f64> = s0
                .iter()
                .zip(step.iter())
                .map(|(s, d)| s - lambda * d)
                .collect();
            match shooter.evaluate(&trial, &mut w) {
                Ok((rt, nt)) if nt < (1.0 - 1e-4 * lambda) * norm => break Some((trial, rt, nt)),
                _ if !fresh || lambda < 1e-4 => break None,
                _ => lambda *= 0.5,
            }
        };
        match accepted {
            Some((trial, rt, nt)) => {
                // Keep the Jacobian while it still contracts the residual fast.
                lu = (nt <= 0.1 * norm).then_some(jac);
                (s0, r, norm) = (trial, rt, nt);
                iterations += 1;
            }
            None => require(!fresh, no_convergence)?,
        }
    }
    let mut nodes = Vec::with_capacity((steps + 1) * 4 * n);
    shooter.march(&s0, &mut w, Some(&mut nodes))?;
    let (dx, alpha, residual) = (shooter.dx, spec.alpha, norm);
    Ok(ForwardSolution {
        n,
        period,
        alpha,
        length,
        dx,
        steps,
        inflow,
        nodes,
        iterations,
        jacobians,
        residual,
    })
}

impl ForwardSolution {
    pub fn period_s(&self) -> f64 {
        self.period
    }

    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    pub fn tube_length_cm(&self) -> f64 {
        self.length
    }

    /// S(t, x): trigonometric in t (any t, periodic), cubic Hermite in x.
    /// NaN if t is not finite or x lies outside [0, L].
    pub fn area(&self, t_s: f64, x_cm: f64) -> f64 {
        self.weights(t_s)
            .map_or(f64::NAN, |w| self.eval(&w, x_cm, 0))
    }

    /// q(t, x), interpolated like `area` (its x-slope is q_x = −S_t).
    pub fn flow(&self, t_s: f64, x_cm: f64) -> f64 {
        self.weights(t_s)
            .map_or(f64::NAN, |w| self.eval(&w, x_cm, 1))
    }

    /// The prescribed inflow actually imposed (band-limited for samples).
    pub fn inlet_flow(&self, t_s: f64) -> f64 {
        self.inflow.inlet_flow(t_s)
    }

    pub fn band_limited_inflow(&self) -> &BandLimitedInflow {
        &self.inflow
    }

    /// `[i][j]` = S(phases[i]·T, positions_cm[j]); phases in [0, 1).
    pub fn sample_areas(&self, phases: &[f64], positions_cm: &[f64]) -> Result<Vec<Vec<f64>>, E> {
        if let Some(&p) = phases.iter().find(|p| !(0.0..1.0).contains(*p)) {
            return Err(E::InvalidPhase(p));
        }
        if let Some(&x) = positions_cm.iter().find(|&&x| self.cell(x).is_none()) {
            return Err(E::PositionOutsideTube(x));
        }
        phases
            .iter()
            .map(|&p| {
                let w = self.weights(p * self.period).ok_or(E::InvalidPhase(p))?;
                Ok(positions_cm.iter().map(|&x| self.eval(&w, x, 0)).collect())
            })
            .collect()
    }

    pub fn newton_iterations(&self) -> usize {
        self.iterations
    }

    pub fn jacobian_evaluations(&self) -> usize {
        self.jacobians
    }

    /// Final Newton residual: max-norm of the outlet and mean-area
    /// conditions (cm/s) relative to the mean wave speed.
    pub fn residual(&self) -> f64 {
        self.residual
    }

    /// Weights of the nodal values at t: the periodic sinc
    /// sin(Nφ/2)/(N tan(φ/2)), whose derivative at the nodes is exactly the
    /// differentiation matrix used in the march.
    fn weights(&self, t_s: f64) -> Option<Vec<f64>> {
        let nf = self.n as f64;
        let theta = (TAU * t_s / self.period).rem_euclid(TAU);
        let kernel = |j: usize| {
            let phi = (theta - TAU * j as f64 / nf + PI).rem_euclid(TAU) - PI;
            if phi.abs() < 1e-12 {
                1.0
            } else {
                (0.5 * nf * phi).sin() / (nf * (0.5 * phi).tan())
            }
        };
        t_s.is_finite().then(|| (0..self.n).map(kernel).collect())
    }

    /// Cell index and local coordinate of x (with rounding slack at the ends).
    fn cell(&self, x: f64) -> Option<(usize, f64)> {
        let slack = 1e-9 * self.length;
        let xi = (x / self.dx).clamp(0.0, self.steps as f64);
        let i = (xi.floor() as usize).min(self.steps - 1);
        (x >= -slack && x <= self.length + slack).then_some((i, xi - i as f64))
    }

    /// field 0 = area, 1 = flow; the x-slope is stored two blocks further on.
    fn eval(&self, w: &[f64], x: f64, field: usize) -> f64 {
        let Some((i, tau)) = self.cell(x) else {
            return f64::NAN;
        };
        let at = |node: usize, block: usize| -> f64 {
            let start = (node * 4 + block) * self.n;
            self.nodes[start..start + self.n]
                .iter()
                .zip(w)
                .map(|(v, k)| v * k)
                .sum()
        };
        let (t2, t3) = (tau * tau, tau * tau * tau);
        (2.0 * t3 - 3.0 * t2 + 1.0) * at(i, field)
            + (t3 - 2.0 * t2 + tau) * self.dx * at(i, field + 2)
            + (3.0 * t2 - 2.0 * t3) * at(i + 1, field)
            + (t3 - t2) * self.dx * at(i + 1, field + 2)
    }
}
