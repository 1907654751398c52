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
        let mut q = self.mean_cm3_s;
        for (k, &(a, b)) in (1..).zip(&self.cos_sin) {
            q += a * (f64::from(k) * w).cos() + b * (f64::from(k) * w).sin();
        }
        q
    }
}

impl Inflow {
    /// The effective inflow for a period and node count. The period is
    /// needed even for `Harmonic`, hence no bare `Inflow::inlet_flow(t)`.
    pub fn band_limited(
        &self,
        period_s: f64,
        time_nodes: usize,
    ) -> Result<BandLimitedInflow, ForwardError> {
        require(
            positive_finite(period_s),
            E::InvalidHeartRate(60.0 / period_s),
        )?;
        let (n, max) = (time_nodes, time_nodes / 4);
        let ok_n = (8..=MAX_TIME_NODES).contains(&n) && n.is_multiple_of(2);
        require(ok_n, E::InvalidTimeNodes(n))?;
        let (mean_cm3_s, cos_sin) = match self {
            Inflow::Harmonic {
                mean_cm3_s,
                cos_sin,
            } => {
                let finite = cos_sin.iter().all(|(a, b)| a.is_finite() && b.is_finite());
                let finite = finite && mean_cm3_s.is_finite();
                require(finite, E::InvalidInflow("non-finite value"))?;
                let given = cos_sin.len();
                require(given <= max, E::TooManyHarmonics { given, max })?;
                (*mean_cm3_s, cos_sin.clone())
            }
            Inflow::Samples { t_s, flow_cm3_s } => {
                let nodal = resample_periodic(t_s, flow_cm3_s, period_s, n)?;
                let nf = n as f64;
                let coefficient = |k: usize| {
                    let phase =
                        |j: usize| Complex::from_polar(1.0, TAU * ((k * j) % n) as f64 / nf);
                    let z: Complex<f64> = (0..n).zip(&nodal).map(|(j, &v)| v * phase(j)).sum();
                    (2.0 * z.re / nf, 2.0 * z.im / nf)
                };
                (
                    nodal.iter().sum::<f64>() / nf,
                    (1..=max).map(coefficient).collect(),
                )
            }
        };
        Ok(BandLimitedInflow {
            period_s,
            mean_cm3_s,
            cos_sin,
        })
    }
}

fn resample_periodic(t: &[f64], f: &[f64], period: f64, n: usize) -> Result<Vec<f64>, E> {
    let check = |ok: bool, why| require(ok, E::InvalidInflow(why));
    check(t.len() == f.len(), "sample lengths differ")?;
    let finite = t.iter().chain(f).all(|v| v.is_finite());
    check(t.len() >= 2 && finite, "need at least two finite samples")?;
    check(
        t.windows(2).all(|w| w[1] > w[0]),
        "times not strictly increasing",
    )?;
    let (t0, last) = (t[0], t.len() - 1);
    check(t[last] - t0 < period, "samples span a period or more")?;
    let resample = |j: usize| {
        let tau = t0 + (j as f64 * period / n as f64 - t0).rem_euclid(period);
        // t[0] <= tau, so i >= 1; i > last is the wrap-around interval.
        let i = t.partition_point(|&ti| ti <= tau).max(1);
        let (ta, fa, tb, fb) = match i > last {
            true => (t[last], f[last], t0 + period, f[0]),
            false => (t[i - 1], f[i - 1], t[i], f[i]),
        };
        fa + (fb - fa) * (tau - ta) / (tb - ta)
    };
    Ok((0..n).map(resample).collect())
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
    pub fn inlet_flow(&self, t_s: f64) -> Result<f64, ForwardError> {
        Ok(self.validate()?.inlet_flow(t_s))
    }

    fn validate(&self) -> Result<BandLimitedInflow, E> {
        let (a, hr, s, l, dx, r) = (
            self.alpha,
            self.heart_rate_bpm,
            self.inlet_mean_area_cm2,
            self.tube_length_cm,
            self.dx_cm,
            self.reflection,
        );
        require(positive_finite(a), E::InvalidAlpha(a))?;
        require(positive_finite(hr), E::InvalidHeartRate(hr))?;
        require(positive_finite(s), E::InvalidArea(s))?;
        require(positive_finite(l), E::InvalidLength(l))?;
        require(positive_finite(dx), E::InvalidDx(dx))?;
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
#[derive(Debug, Clone)]
struct Shooter {
    n: usize,
    alpha: f64,
    period: f64,
    reflection: f64,
    mean_area: f64,
    c_mean: f64,
    length: f64,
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
        let (c, l) = (self.c_mean, self.length);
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
    sh: Shooter,
    inflow: BandLimitedInflow,
    /// Per x node: [S(t_j), q(t_j), S_x(t_j), q_x(t_j)], each N long.
    nodes: Vec<f64>,
    iterations: usize,
    jacobians: usize,
    residual: f64,
}

/// Solve for the exact periodic state described by `spec`.
pub fn solve(spec: &ForwardSpec) -> Result<ForwardSolution, ForwardError> {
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
    let at_inlet = E::Sonic {
        x_cm: 0.0,
        t_s: 0.0,
    };
    require(mean_u.abs() < c_mean, at_inlet)?;
    let nf = n as f64;
    let shooter = Shooter {
        n,
        alpha: spec.alpha,
        period,
        reflection: spec.reflection,
        mean_area: spec.inlet_mean_area_cm2,
        c_mean,
        length,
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
        let residual = norm;
        let no_convergence = E::NoConvergence {
            iterations,
            residual,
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
    let (sh, residual) = (shooter, norm);
    Ok(ForwardSolution {
        sh,
        inflow,
        nodes,
        iterations,
        jacobians,
        residual,
    })
}

impl ForwardSolution {
    pub fn period_s(&self) -> f64 {
        self.sh.period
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
    pub fn sample_areas(
        &self,
        phases: &[f64],
        positions_cm: &[f64],
    ) -> Result<Vec<Vec<f64>>, ForwardError> {
        if let Some(&p) = phases.iter().find(|p| !(0.0..1.0).contains(*p)) {
            return Err(E::InvalidPhase(p));
        }
        if let Some(&x) = positions_cm.iter().find(|&&x| self.cell(x).is_none()) {
            return Err(E::PositionOutsideTube(x));
        }
        phases
            .iter()
            .map(|&p| {
                let w = self.weights(p * self.sh.period).ok_or(E::InvalidPhase(p))?;
                Ok(positions_cm.iter().map(|&x| self.eval(&w, x, 0)).collect())
            })
            .collect()
    }

    /// S at `phases` seen through a temporal window: per phase the weighted
    /// mean of S(t, x) over `nodes` (offsets from the phase in fractions of
    /// the cycle, weights summing to 1), `[i][j]` as in [`Self::sample_areas`].
    pub fn sample_areas_through(
        &self,
        phases: &[f64],
        positions_cm: &[f64],
        nodes: &[(f64, f64)],
    ) -> Result<Vec<Vec<f64>>, ForwardError> {
        if let Some(&p) = phases.iter().find(|p| !(0.0..1.0).contains(*p)) {
            return Err(E::InvalidPhase(p));
        }
        if let Some(&x) = positions_cm.iter().find(|&&x| self.cell(x).is_none()) {
            return Err(E::PositionOutsideTube(x));
        }
        let period = self.sh.period;
        phases
            .iter()
            .map(|&p| {
                let mut row = vec![0.0; positions_cm.len()];
                for &(offset, weight) in nodes {
                    let w = self
                        .weights((p + offset) * period)
                        .ok_or(E::InvalidPhase(p))?;
                    for (v, &x) in row.iter_mut().zip(positions_cm) {
                        *v += weight * self.eval(&w, x, 0);
                    }
                }
                Ok(row)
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
        let nf = self.sh.n as f64;
        let theta = (TAU * t_s / self.sh.period).rem_euclid(TAU);
        let kernel = |j: usize| {
            let phi = (theta - TAU * j as f64 / nf + PI).rem_euclid(TAU) - PI;
            if phi.abs() < 1e-12 {
                1.0
            } else {
                (0.5 * nf * phi).sin() / (nf * (0.5 * phi).tan())
            }
        };
        t_s.is_finite()
            .then(|| (0..self.sh.n).map(kernel).collect())
    }

    /// Cell index and local coordinate of x (with rounding slack at the ends).
    fn cell(&self, x: f64) -> Option<(usize, f64)> {
        let (slack, steps) = (1e-9 * self.sh.length, self.sh.steps);
        let xi = (x / self.sh.dx).clamp(0.0, steps as f64);
        let i = (xi.floor() as usize).min(steps - 1);
        (x >= -slack && x <= self.sh.length + slack).then_some((i, xi - i as f64))
    }

    /// field 0 = area, 1 = flow; the x-slope is stored two blocks further on.
    fn eval(&self, w: &[f64], x: f64, field: usize) -> f64 {
        let Some((i, tau)) = self.cell(x) else {
            return f64::NAN;
        };
        let (n, dx) = (self.sh.n, self.sh.dx);
        let at = |node: usize, block: usize| -> f64 {
            let v = &self.nodes[(node * 4 + block) * n..][..n];
            v.iter().zip(w).map(|(v, k)| v * k).sum()
        };
        let (t2, t3) = (tau * tau, tau * tau * tau);
        (2.0 * t3 - 3.0 * t2 + 1.0) * at(i, field)
            + (t3 - 2.0 * t2 + tau) * dx * at(i, field + 2)
            + (3.0 * t2 - 2.0 * t3) * at(i + 1, field)
            + (t3 - t2) * dx * at(i + 1, field + 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::OnceLock;
    use std::time::Instant;

    const S_BAR: f64 = 4.0;
    const SPEEDS_M_S: [f64; 3] = [2.0, 5.0, 8.0];

    /// The realistic case (values shared with the main crate's tests).
    fn spec(c_m_s: f64, time_nodes: usize, dx_cm: f64) -> ForwardSpec {
        let cos_sin = vec![(60.0, 20.0), (15.0, -25.0), (-8.0, 5.0)];
        ForwardSpec {
            alpha: ForwardSpec::wave_speed_alpha(c_m_s * 100.0, S_BAR),
            heart_rate_bpm: 60.0,
            inlet_mean_area_cm2: S_BAR,
            tube_length_cm: 15.0,
            reflection: 0.5,
            inflow: Inflow::Harmonic {
                mean_cm3_s: 80.0,
                cos_sin,
            },
            time_nodes,
            dx_cm,
        }
    }

    /// The realistic inflow written out by hand (T = 1 s).
    fn q_realistic(t: f64) -> f64 {
        let (c, s) = (|k: f64| (k * TAU * t).cos(), |k: f64| (k * TAU * t).sin());
        80.0 + 60.0 * c(1.0) + 20.0 * s(1.0) + 15.0 * c(2.0) - 25.0 * s(2.0) - 8.0 * c(3.0)
            + 5.0 * s(3.0)
    }

    /// Default-resolution realistic solutions, solved once and shared.
    fn realistic() -> &'static [(ForwardSolution, ForwardSpec)] {
        static CACHE: OnceLock<Vec<(ForwardSolution, ForwardSpec)>> = OnceLock::new();
        CACHE.get_or_init(|| {
            let timed = |c: f64| {
                let (spec, start) = (spec(c, DEFAULT_TIME_NODES, DEFAULT_DX_CM), Instant::now());
                let sol = solve(&spec).unwrap();
                let secs = start.elapsed().as_secs_f64();
                let (it, res) = (sol.newton_iterations(), sol.residual());
                let jac = sol.jacobian_evaluations();
                println!(
                    "c = {c} m/s: {secs:.3} s, {it} Newton steps, {jac} Jacobians, res {res:.1e}"
                );
                assert!(it <= 10 && res <= NEWTON_TOLERANCE);
                (sol, spec)
            };
            SPEEDS_M_S.iter().map(|&c| timed(c)).collect()
        })
    }

    fn grid(m: usize) -> Vec<f64> {
        (0..m).map(|i| i as f64 / m as f64).collect()
    }

    fn max_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
        let pairs = a.iter().flatten().zip(b.iter().flatten());
        pairs.fold(0.0, |m, (x, y)| f64::max(m, (x - y).abs()))
    }

    /// Fourth-order central first and second differences; Simpson's rule.
    fn d1(f: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
        (f(x - 2.0 * h) - 8.0 * f(x - h) + 8.0 * f(x + h) - f(x + 2.0 * h)) / (12.0 * h)
    }

    fn d2(f: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
        let outer = f(x - 2.0 * h) + f(x + 2.0 * h);
        (16.0 * (f(x - h) + f(x + h)) - outer - 30.0 * f(x)) / (12.0 * h * h)
    }

    fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64, m: usize) -> f64 {
        let h = (b - a) / m as f64;
        let weight = |i: usize| if i % 2 == 1 { 4.0 } else { 2.0 };
        let inner: f64 = (1..m).map(|i| f(a + i as f64 * h) * weight(i)).sum();
        (f(a) + f(b) + inner) * h / 3.0
    }

    /// Linear theory in characteristic variables: per harmonic
    /// W_plus' = Re F e^{i(kωt − κ₊x)}, W_minus' = Re G e^{i(kωt − κ₋x)},
    /// κ± = kω/(U ± c); then s = S(W_plus' − W_minus')/(2c) and
    /// q' = S(W_plus' + W_minus')/2 + U·s. The outlet condition gives
    /// G e^{−iκ₋L} = −R F e^{−iκ₊L}; the inlet gives q'(t, 0) = Q'(t).
    fn linear_area(spec: &ForwardSpec, t: f64, x: f64) -> f64 {
        let Inflow::Harmonic {
            mean_cm3_s,
            cos_sin,
        } = &spec.inflow
        else {
            return f64::NAN;
        };
        let (s, l) = (spec.inlet_mean_area_cm2, spec.tube_length_cm);
        let (c, u) = ((spec.alpha / s.sqrt()).sqrt(), mean_cm3_s / s);
        let mut area = s;
        for (k, &(a, b)) in (1..).zip(cos_sin) {
            let wk = f64::from(k) * TAU / spec.period_s();
            let (kp, km) = (wk / (u + c), wk / (u - c));
            let g = -spec.reflection * Complex::from_polar(1.0, -(kp - km) * l); // G = g F
            let f = Complex::new(a, -b) / (s * (1.0 + g) / 2.0 + u * s * (1.0 - g) / (2.0 * c));
            let wave = |amp: Complex<f64>, kappa: f64| {
                (amp * Complex::from_polar(1.0, wk * t - kappa * x)).re
            };
            area += s * (wave(f, kp) - wave(g * f, km)) / (2.0 * c);
        }
        area
    }

    #[test]
    fn small_amplitude_matches_linear_theory() {
        let (c, l) = (500.0, 30.0);
        for r in [0.0, 0.6] {
            let mut errors = Vec::new();
            for eps in [1e-4, 2e-4] {
                let (mean_cm3_s, a) = (1e-3 * c * S_BAR, eps * c * S_BAR);
                let cos_sin = vec![(0.8 * a, 0.6 * a), (-0.3 * a, 0.4 * a)];
                let mut spec = spec(c / 100.0, 32, 0.1);
                (spec.heart_rate_bpm, spec.tube_length_cm, spec.reflection) = (75.0, l, r);
                spec.inflow = Inflow::Harmonic {
                    mean_cm3_s,
                    cos_sin,
                };
                let sol = solve(&spec).unwrap();
                let (mut err, mut signal) = (0.0_f64, 0.0_f64);
                for (p, j) in grid(20)
                    .into_iter()
                    .flat_map(|p| (0..=10).map(move |j| (p, j)))
                {
                    let (t, x) = (p * spec.period_s(), j as f64 * l / 10.0);
                    let lin = linear_area(&spec, t, x);
                    err = err.max((sol.area(t, x) - lin).abs());
                    signal = signal.max((lin - S_BAR).abs());
                }
                println!(
                    "R = {r}, eps = {eps:e}: |S − S_lin| / |S_lin − S̄| = {:.2e}",
                    err / signal
                );
                // The neglected terms are O(eps²), i.e. O(eps) relative to the signal.
                assert!(err / signal < 5.0 * eps);
                errors.push(err);
            }
            let ratio = errors[1] / errors[0];
            assert!(
                (3.6..4.4).contains(&ratio),
                "not amplitude² scaling: ratio {ratio}"
            );
        }
    }

    #[test]
    fn rk4_order_and_time_resolution() {
        let phases = grid(16);
        let xs: Vec<f64> = (0..=5).map(|j| 3.0 * j as f64).collect(); // nodes of every grid used
        let areas = |s: ForwardSpec| solve(&s).unwrap().sample_areas(&phases, &xs).unwrap();
        for c in SPEEDS_M_S {
            let a = [1.0, 0.5, 0.25].map(|dx| areas(spec(c, DEFAULT_TIME_NODES, dx)));
            let (e1, e2) = (max_diff(&a[0], &a[1]), max_diff(&a[1], &a[2]));
            let order = (e1 / e2).log2();
            println!(
                "c = {c} m/s: dx 1 -> 0.5 -> 0.25 changes {e1:.2e}, {e2:.2e}, order {order:.3}"
            );
            assert!((order - 4.0).abs() < 0.25);
        }
        let base = realistic()[1].0.sample_areas(&phases, &xs).unwrap();
        let d = max_diff(
            &base,
            &areas(spec(5.0, DEFAULT_TIME_NODES, DEFAULT_DX_CM / 2.0)),
        );
        println!("c = 5 m/s: default dx -> dx/2 change {d:.2e} cm²");
        assert!(d < 1e-11 * S_BAR);
        // Spectral in time: at the default N = 64, doubling N changes nothing.
        for c in SPEEDS_M_S {
            let a = [32, 64, 128].map(|n| areas(spec(c, n, 0.25)));
            let (coarse, fine) = (max_diff(&a[0], &a[1]), max_diff(&a[1], &a[2]));
            println!("c = {c} m/s: N 32 -> 64 change {coarse:.2e}, 64 -> 128 {fine:.2e} cm²");
            assert!(fine < 1e-11 * S_BAR && coarse < 1e-8 * S_BAR);
        }
    }

    #[test]
    fn pde_holds_at_interior_points() {
        for (sol, spec) in realistic() {
            let (ht, hx, alpha) = (1e-3 * sol.period_s(), 1e-2, spec.alpha);
            let (s, q) = (|t, x| sol.area(t, x), |t, x| sol.flow(t, x));
            let flux = |t, x| q(t, x) * q(t, x) / s(t, x) + 2.0 * alpha * s(t, x).sqrt();
            let (mut mass, mut momentum, mut st_max, mut qt_max) =
                (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
            for p in [0.05, 0.23, 0.41, 0.6, 0.77, 0.93] {
                for x in [1.3, 5.05, 9.7, 13.62] {
                    let t = p * sol.period_s();
                    let (st, qt) = (d1(|t| s(t, x), t, ht), d1(|t| q(t, x), t, ht));
                    mass = mass.max((st + d1(|x| q(t, x), x, hx)).abs());
                    momentum = f64::max(momentum, (qt + d1(|x| flux(t, x), x, hx)).abs());
                    (st_max, qt_max) = (st_max.max(st.abs()), qt_max.max(qt.abs()));
                }
            }
            let (mass, momentum) = (mass / st_max, momentum / qt_max);
            println!("PDE relative residuals: mass {mass:.1e}, momentum {momentum:.1e}");
            assert!(mass < 1e-7 && momentum < 1e-7);
        }
    }

    #[test]
    fn outlet_condition_and_inlet_flow() {
        for (sol, spec) in realistic() {
            let (n, l, alpha) = (spec.time_nodes, spec.tube_length_cm, spec.alpha);
            let ts: Vec<f64> = grid(n).iter().map(|p| p * sol.period_s()).collect();
            let oscillating = |sign: f64| -> Vec<f64> {
                let w = |t| {
                    let s = sol.area(t, l);
                    sol.flow(t, l) / s + sign * 4.0 * (alpha / s.sqrt()).sqrt()
                };
                let v: Vec<f64> = ts.iter().map(|&t| w(t)).collect();
                let mean = v.iter().sum::<f64>() / n as f64;
                v.iter().map(|x| x - mean).collect()
            };
            let (w_plus, w_minus) = (oscillating(-1.0), oscillating(1.0));
            let bc = w_plus
                .iter()
                .zip(&w_minus)
                .map(|(p, m)| (m + 0.5 * p).abs());
            let swing = w_plus.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            let c = (alpha / S_BAR.sqrt()).sqrt();
            assert!(bc.fold(0.0, f64::max) < 1e-10 * c && swing > 1.0);
            let mean_s0 = ts.iter().map(|&t| sol.area(t, 0.0)).sum::<f64>() / n as f64;
            assert!((mean_s0 - S_BAR).abs() < 1e-11 * S_BAR);
            for t in (0..37).map(|i| 0.0271 * i as f64 - 0.3) {
                assert!(
                    (sol.flow(t, 0.0) - q_realistic(t)).abs() < 1e-10 * 200.0,
                    "t = {t}"
                );
                assert!((sol.inlet_flow(t) - q_realistic(t)).abs() < 1e-10 * 200.0);
            }
        }
    }

    #[test]
    fn riccati_identity_on_sub_segment() {
        let (x0, len) = (3.0, 9.0);
        for (sol, spec) in realistic() {
            let (h, alpha, x1) = (1e-3 * sol.period_s(), spec.alpha, x0 + len);
            let (mut worst, mut scale) = (0.0_f64, 0.0_f64);
            for t in grid(16) {
                let q = sol.flow(t, x0);
                let lhs = len * d1(|t| sol.flow(t, x0), t, h);
                // Phi(t, x0+L) = −∫ S_t dy and ∫ Phi_t dx = −∫ (x0+L−y) S_tt dy.
                let phi = -simpson(|y| d1(|t| sol.area(t, y), t, h), x0, x1, 90);
                let phi_t = |y| (x1 - y) * d2(|t| sol.area(t, y), t, h);
                let int_phi_t = -simpson(phi_t, x0, x1, 90);
                let (s0, sl) = (sol.area(t, x0), sol.area(t, x1));
                let convective = q * q * (1.0 / sl - 1.0 / s0) + (2.0 * q + phi) * phi / sl;
                let rhs = -(convective + int_phi_t + 2.0 * alpha * (sl.sqrt() - s0.sqrt()));
                (worst, scale) = (worst.max((lhs - rhs).abs()), scale.max(lhs.abs()));
            }
            println!("Riccati identity: relative residual {:.1e}", worst / scale);
            assert!(worst / scale < 1e-7);
        }
    }

    fn samples(t_s: Vec<f64>, f: impl Fn(f64) -> f64) -> Inflow {
        let flow_cm3_s = t_s.iter().map(|&t| f(t)).collect();
        Inflow::Samples { t_s, flow_cm3_s }
    }

    #[test]
    fn samples_inflow_path() {
        // Node-aligned samples of a band-limited curve reproduce the
        // harmonic solution.
        let harmonic = spec(5.0, 32, 0.25);
        let sampled = ForwardSpec {
            inflow: samples(grid(32), q_realistic),
            ..harmonic.clone()
        };
        let (phases, xs) = (grid(8), [0.0, 4.0, 11.0, 15.0]);
        let a = solve(&harmonic)
            .unwrap()
            .sample_areas(&phases, &xs)
            .unwrap();
        let b = solve(&sampled).unwrap().sample_areas(&phases, &xs).unwrap();
        assert!(max_diff(&a, &b) < 1e-12 * S_BAR);
        // Harmonics above N/4 are removed exactly (k = 10 > 32/4).
        let aliased = |t: f64| q_realistic(t) + 7.0 * (10.0 * TAU * t).cos();
        let spec_hi = ForwardSpec {
            inflow: samples(grid(32), aliased),
            ..harmonic
        };
        for t in grid(50) {
            assert!((spec_hi.inlet_flow(t).unwrap() - q_realistic(t)).abs() < 2e-9);
        }
        // A smooth waveform on a shifted, non-uniform grid: the imposed curve
        // is close to it, and the solution uses exactly that curve.
        let g = |t: f64| {
            let w = TAU * t;
            70.0 + 55.0 * w.sin() + 25.0 * (2.0 * w - 0.4).cos() + 6.0 * (5.0 * w).sin()
        };
        let jitter = |i: usize| 0.1 + (i as f64 + 0.35 * (2.0 * i as f64).sin()) / 400.0;
        let mut spec = spec(5.0, DEFAULT_TIME_NODES, 0.1);
        spec.inflow = samples((0..400).map(jitter).collect(), g);
        let sol = solve(&spec).unwrap();
        for t in grid(97) {
            let q = sol.inlet_flow(t);
            assert!((q - g(t)).abs() < 0.05, "t = {t}: {q} vs {}", g(t));
            assert!((q - spec.inlet_flow(t).unwrap()).abs() < 1e-12);
            assert!((sol.flow(t, 0.0) - q).abs() < 1e-8);
        }
        assert_eq!(
            sol.band_limited_inflow().cos_sin.len(),
            DEFAULT_TIME_NODES / 4
        );
    }

    #[test]
    fn rejects_bad_input_and_sonic_flow() {
        let ok = || spec(5.0, DEFAULT_TIME_NODES, 0.5);
        // Each case breaks one thing; the error kind must match.
        type Case = (fn(&mut ForwardSpec), ForwardError);
        let (x_cm, t_s, inflow) = (0.0, 0.0, E::InvalidInflow(""));
        let cases: [Case; 20] = [
            (|s| s.alpha = 0.0, E::InvalidAlpha(0.0)),
            (|s| s.alpha = f64::NAN, E::InvalidAlpha(0.0)),
            (|s| s.heart_rate_bpm = -60.0, E::InvalidHeartRate(0.0)),
            (|s| s.inlet_mean_area_cm2 = 0.0, E::InvalidArea(0.0)),
            (|s| s.tube_length_cm = f64::INFINITY, E::InvalidLength(0.0)),
            (|s| s.dx_cm = -0.1, E::InvalidDx(0.0)),
            (|s| s.reflection = 1.0, E::InvalidReflection(0.0)),
            (|s| s.reflection = -0.1, E::InvalidReflection(0.0)),
            (|s| s.time_nodes = 6, E::InvalidTimeNodes(0)),
            (|s| s.time_nodes = 65, E::InvalidTimeNodes(0)),
            (|s| s.time_nodes = 8192, E::InvalidTimeNodes(0)),
            (
                |s| s.time_nodes = 8,
                E::TooManyHarmonics { given: 3, max: 2 },
            ),
            (
                |s| s.dx_cm = 1e-9,
                E::ProblemTooLarge {
                    steps: 0.0,
                    time_nodes: 0,
                },
            ),
            (|s| s.inflow = flat(vec![]), inflow.clone()),
            (|s| s.inflow = flat(vec![0.0, 1.0]), inflow.clone()),
            (|s| s.inflow = flat(vec![0.0, f64::NAN]), inflow.clone()),
            (|s| s.inflow = flat(vec![0.0, 0.5, 0.5]), inflow.clone()),
            (|s| truncate_flow(&mut s.inflow), inflow),
            // Mean flow faster than the waves; a pulse too strong to stay subsonic.
            (|s| s.inflow = harmonic(1e4, vec![]), E::Sonic { x_cm, t_s }),
            (
                |s| s.inflow = harmonic(80.0, vec![(1200.0, 0.0)]),
                E::Sonic { x_cm, t_s },
            ),
        ];
        for (modify, want) in &cases {
            let mut spec = ok();
            modify(&mut spec);
            let err = solve(&spec).map(|_| ()).unwrap_err();
            assert_eq!(
                std::mem::discriminant(&err),
                std::mem::discriminant(want),
                "{err}"
            );
        }
        let sol = solve(&ok()).unwrap();
        assert_eq!(sol.sample_areas(&[1.0], &[1.0]), Err(E::InvalidPhase(1.0)));
        let outside = sol.sample_areas(&[0.5], &[15.5]);
        assert_eq!(outside, Err(E::PositionOutsideTube(15.5)));
        assert!(sol.sample_areas(&[0.5], &[f64::NAN]).is_err());
        assert!(sol.area(0.1, -1.0).is_nan() && sol.flow(f64::NAN, 1.0).is_nan());
    }

    fn harmonic(mean_cm3_s: f64, cos_sin: Vec<(f64, f64)>) -> Inflow {
        Inflow::Harmonic {
            mean_cm3_s,
            cos_sin,
        }
    }

    fn flat(t_s: Vec<f64>) -> Inflow {
        samples(t_s, |_| 1.0)
    }

    fn truncate_flow(inflow: &mut Inflow) {
        *inflow = flat(vec![0.0, 0.5]);
        if let Inflow::Samples { flow_cm3_s, .. } = inflow {
            flow_cm3_s.pop();
        }
    }
}
