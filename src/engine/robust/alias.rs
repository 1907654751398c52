//! Harmonics above N/2, told apart from the ones they fold onto by their
//! shape along the segment. Sampled at N equally spaced phases, harmonic k
//! lands in bin k mod N (or, conjugated, in N - k mod N): in bin m a forward
//! wave of harmonic N - m looks like a backward wave of harmonic m, but with
//! the wavenumber of N - m, and a two-wave fit of bin m alone reads its
//! (N - m)/m times steeper gradient as flow. A steep pulse (the physiological
//! one) carries enough of them to ruin even the first flow harmonic at 10
//! phases. So a bin's model may hold, besides its own two waves, the two
//! waves of harmonic N - m, its lowest alias. One is kept only when the
//! data demand it (a likelihood-ratio test against the noise of the fullest
//! model), its shape is told apart from the bin's own (variance inflation),
//! and it leaves the bin most of what it tells of the wave speed. Over a
//! 10 cm segment that admits the short waves of a slow tube (harmonics
//! 15-19 at 20 phases and 2 m/s) and nothing at 5 m/s or at 10 phases, where
//! an alias's shape is nearly the bin's own (variance inflated 4,900 times
//! for harmonic 9 beside 1 at 5 m/s). The kept aliases enter the wave-speed
//! likelihood and are a nuisance for the flow, which is computed from the
//! bins' own waves.

use nalgebra::{Complex, DMatrix, DVector, Matrix4, Vector4};

use super::covariance::AreaErrors;
use super::model::{Basis, Harmonics, WaveModel, bin_of};

type C64 = Complex<f64>;

/// One part of a bin's model: the two waves of harmonic `k`, arriving
/// conjugated when `conj`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Component {
    pub k: usize,
    pub conj: bool,
}

/// Per bin (index m - 1), the aliased harmonics its model holds besides its own.
pub type Aliases = Vec<Vec<Component>>;

/// 99.9 % point of χ² with 4 degrees of freedom (two complex amplitudes).
const CHI2_4_999: f64 = 18.466_826_952_903_2;
/// An alias may take at most 90 % of what the bin tells of η: one that
/// takes more leaves the wave speed to the other bins and to the aliases,
/// and it then drifts to where more aliases fit (on the physiological pulse
/// at 2 m/s, admitting harmonic 13 beside 7 took c 29 % low). Unlike the
/// variance limit below, this one sets no cliff: results hold for limits
/// from 16 to 100 there.
const INFO_KEPT: f64 = 0.1;
/// Noise assumed at least this fraction of the RMS pulsatile area signal.
const NOISE_FLOOR: f64 = 1e-3;
/// The most an alias may inflate the variance of the bin's own amplitudes
/// (evaluated at the fast end of the Birge-widened interval, where the
/// shapes are most alike): beyond it they are too alike to tell apart.
const MAX_INFLATION: f64 = 16.0;

/// The highest harmonic a model with these aliases holds.
pub fn highest(aliases: &Aliases, bins: usize) -> usize {
    aliases
        .iter()
        .flatten()
        .map(|c| c.k)
        .max()
        .unwrap_or(0)
        .max(bins)
}

/// The aliased harmonics, increasing.
pub fn modelled(aliases: &Aliases) -> Vec<usize> {
    let mut ks: Vec<usize> = aliases.iter().flatten().map(|c| c.k).collect();
    ks.sort_unstable();
    ks.dedup();
    ks
}

/// The harmonics K < k < N, each folding conjugated into bin N - k: the
/// lowest, and so the strongest, alias of every bin.
pub fn candidates(phases: usize, bins: usize) -> Aliases {
    let mut out: Aliases = vec![Vec::new(); bins];
    for k in bins + 1..phases {
        if let Some((bin, conj)) = bin_of(k, phases, bins) {
            out[bin - 1].push(Component { k, conj });
        }
    }
    out
}

/// The column of a component's first (`second` false) or second basis
/// function at position j, as it appears in the bin.
fn column(basis: &Basis, comp: Component, second: bool, j: usize) -> C64 {
    let k = comp.k - 1;
    let ph = if comp.conj {
        basis.phase[k][j].conj()
    } else {
        basis.phase[k][j]
    };
    ph * if second { basis.s[k][j] } else { basis.c[k][j] }
}

/// A bin's least-squares fit on several components.
#[derive(Debug, Clone)]
pub struct BinFit {
    /// (A, B) per component, in the harmonic's own convention (a conjugated
    /// arrival undone).
    pub coefs: Vec<[C64; 2]>,
    pub residual: Vec<C64>,
    pub r: f64,
}

/// A bin's columns, position-major (`cols[j * p + i]`).
fn columns(basis: &Basis, comps: &[Component], n: usize) -> Vec<C64> {
    let p = 2 * comps.len();
    let mut cols = Vec::with_capacity(n * p);
    for j in 0..n {
        for &c in comps {
            cols.push(column(basis, c, false, j));
            cols.push(column(basis, c, true, j));
        }
    }
    cols
}

/// The normal matrix of the columns scaled to unit norm, and the scales.
fn gram(cols: &[C64], p: usize) -> Option<(DMatrix<C64>, Vec<f64>)> {
    let mut g = DMatrix::<C64>::zeros(p, p);
    for row in cols.chunks_exact(p) {
        for i in 0..p {
            let ci = row[i].conj();
            for k in 0..=i {
                g[(i, k)] += ci * row[k];
            }
        }
    }
    let scale: Vec<f64> = (0..p).map(|i| g[(i, i)].re.sqrt()).collect();
    if scale.iter().any(|s| s.is_nan() || *s <= 0.0) {
        return None;
    }
    for i in 0..p {
        for k in 0..i {
            let v = g[(i, k)] / (scale[i] * scale[k]);
            g[(i, k)] = v;
            g[(k, i)] = v.conj();
        }
        g[(i, i)] = C64::new(1.0 + 1e-13, 0.0);
    }
    Some((g, scale))
}

/// An orthonormal basis of the space a bin's fit spans (modified
/// Gram-Schmidt; a column nearly inside the others' span is dropped).
pub fn orthonormal_columns(basis: &Basis, comps: &[Component], n: usize) -> Vec<Vec<C64>> {
    let p = 2 * comps.len();
    let cols = columns(basis, comps, n);
    let mut out: Vec<Vec<C64>> = Vec::with_capacity(p);
    for i in 0..p {
        let mut v: Vec<C64> = cols.chunks_exact(p).map(|row| row[i]).collect();
        let norm0 = v.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
        for u in &out {
            let dot: C64 = u.iter().zip(&v).map(|(a, b)| a.conj() * b).sum();
            v.iter_mut().zip(u).for_each(|(b, a)| *b -= dot * a);
        }
        let norm = v.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
        if norm > 1e-8 * norm0 && norm > 0.0 {
            v.iter_mut().for_each(|z| *z /= norm);
            out.push(v);
        }
    }
    out
}

/// How much the other components inflate the variance of the first one's
/// amplitudes (1: orthogonal to it; infinite when singular).
pub fn inflation(basis: &Basis, comps: &[Component], n: usize) -> f64 {
    let p = 2 * comps.len();
    let Some((g, _)) = gram(&columns(basis, comps, n), p) else {
        return f64::INFINITY;
    };
    let own = g.view((0, 0), (2, 2)).into_owned();
    match (g.cholesky(), own.cholesky()) {
        (Some(all), Some(own)) => {
            let (gi, oi) = (all.inverse(), own.inverse());
            (0..2)
                .map(|i| gi[(i, i)].re / oi[(i, i)].re)
                .fold(1.0, f64::max)
        }
        _ => f64::INFINITY,
    }
}

/// Least squares of `y` on the two waves of every component of `comps`
/// (columns scaled to unit norm, so a nearly collinear alias costs digits
/// of its own amplitude only). None when the normal matrix is singular.
pub fn fit_bin(basis: &Basis, comps: &[Component], y: &[C64]) -> Option<BinFit> {
    let (n, p) = (y.len(), 2 * comps.len());
    let cols = columns(basis, comps, n);
    let (g, scale) = gram(&cols, p)?;
    let mut rhs = DVector::<C64>::zeros(p);
    for (row, yj) in cols.chunks_exact(p).zip(y) {
        for i in 0..p {
            rhs[i] += row[i].conj() * yj;
        }
    }
    for i in 0..p {
        rhs[i] /= scale[i];
    }
    let x = g.cholesky()?.solve(&rhs);
    let x: Vec<C64> = x.iter().zip(&scale).map(|(v, s)| v / *s).collect();
    let residual: Vec<C64> = cols
        .chunks_exact(p)
        .zip(y)
        .map(|(row, yj)| yj - row.iter().zip(&x).map(|(c, v)| c * v).sum::<C64>())
        .collect();
    let r = residual.iter().map(|z| z.norm_sqr()).sum();
    let coefs = comps
        .iter()
        .zip(x.chunks_exact(2))
        .map(|(c, ab)| {
            if c.conj {
                [ab[0].conj(), ab[1].conj()]
            } else {
                [ab[0], ab[1]]
            }
        })
        .collect();
    Some(BinFit { coefs, residual, r })
}

/// The fit of a bin with its own harmonic and one alias, writing the
/// amplitudes into `coefs` (indexed by k - 1) and returning the summed
/// squared residual: [`fit_bin`] without its allocations, for the
/// likelihood's many evaluations. Other component counts go through it.
pub fn fit_into(
    basis: &Basis,
    comps: &[Component],
    y: &[C64],
    coefs: &mut [[C64; 2]],
) -> Option<f64> {
    if comps.len() != 2 {
        let fit = fit_bin(basis, comps, y)?;
        for (c, ab) in comps.iter().zip(fit.coefs) {
            coefs[c.k - 1] = ab;
        }
        return Some(fit.r);
    }
    let row = |j: usize| -> [C64; 4] {
        [
            column(basis, comps[0], false, j),
            column(basis, comps[0], true, j),
            column(basis, comps[1], false, j),
            column(basis, comps[1], true, j),
        ]
    };
    let mut g = Matrix4::<C64>::zeros();
    let mut rhs = Vector4::<C64>::zeros();
    for (j, yj) in y.iter().enumerate() {
        let f = row(j);
        for i in 0..4 {
            let ci = f[i].conj();
            rhs[i] += ci * yj;
            for k in 0..=i {
                g[(i, k)] += ci * f[k];
            }
        }
    }
    let scale: [f64; 4] = std::array::from_fn(|i| g[(i, i)].re.sqrt());
    if scale.iter().any(|s| s.is_nan() || *s <= 0.0) {
        return None;
    }
    for i in 0..4 {
        for k in 0..i {
            let v = g[(i, k)] / (scale[i] * scale[k]);
            g[(i, k)] = v;
            g[(k, i)] = v.conj();
        }
        g[(i, i)] = C64::new(1.0 + 1e-13, 0.0);
        rhs[i] /= scale[i];
    }
    let x = g.cholesky()?.solve(&rhs);
    let x: [C64; 4] = std::array::from_fn(|i| x[i] / scale[i]);
    let r = y
        .iter()
        .enumerate()
        .map(|(j, yj)| {
            let f = row(j);
            (yj - (f[0] * x[0] + f[1] * x[1] + f[2] * x[2] + f[3] * x[3])).norm_sqr()
        })
        .sum();
    for (c, ab) in comps.iter().zip(x.chunks_exact(2)) {
        coefs[c.k - 1] = if c.conj {
            [ab[0].conj(), ab[1].conj()]
        } else {
            [ab[0], ab[1]]
        };
    }
    Some(r)
}

/// What a bin's fit tells of η: |D|², D the change of the fitted curve
/// with η at fixed amplitudes, less its part the bin's columns can take up.
fn eta_information(
    at: &Basis,
    plus: &Basis,
    minus: &Basis,
    d: f64,
    comps: &[Component],
    y: &[C64],
) -> Option<f64> {
    let fit = fit_bin(at, comps, y)?;
    let k_max = comps.iter().map(|c| c.k).max()?;
    let mut coefs = vec![[C64::new(0.0, 0.0); 2]; k_max];
    for (c, ab) in comps.iter().zip(&fit.coefs) {
        coefs[c.k - 1] = *ab;
    }
    let v: Vec<C64> = (0..y.len())
        .map(|j| (predict(plus, comps, &coefs, j) - predict(minus, comps, &coefs, j)) / (2.0 * d))
        .collect();
    fit_bin(at, comps, &v).map(|f| f.r)
}

/// The bin's model value at position j for harmonic coefficients `coefs`
/// (indexed by k - 1).
pub fn predict(basis: &Basis, comps: &[Component], coefs: &[[C64; 2]], j: usize) -> C64 {
    comps
        .iter()
        .map(|&c| {
            let [a, b] = coefs[c.k - 1];
            let (a, b) = if c.conj { (a.conj(), b.conj()) } else { (a, b) };
            column(basis, c, false, j) * a + column(basis, c, true, j) * b
        })
        .sum()
}

/// The components of bin m (1-based): its own harmonic, then its aliases.
pub fn components(aliases: &Aliases, m: usize) -> Vec<Component> {
    let mut comps = vec![Component { k: m, conj: false }];
    if let Some(a) = aliases.get(m - 1) {
        comps.extend(a.iter().copied());
    }
    comps
}

/// The aliases the data demand at η: per bin, the candidate that lowers the
/// residual significantly (p < 0.001 against the noise of the model with
/// every candidate), and whose shape is told apart from the bin's own
/// waves at η = `fast` ([`MAX_INFLATION`]) without taking the bin's
/// information on η ([`INFO_KEPT`]).
pub fn select(h: &Harmonics, model: &WaveModel, eta: f64, fast: f64, data: &[Vec<C64>]) -> Aliases {
    let bins = data.len();
    let top_k = h.phases + bins;
    let d = 1e-4 * eta.abs();
    let mut b = [(); 4].map(|_| Basis::default());
    for (basis, e) in b.iter_mut().zip([eta, fast.min(eta), eta + d, eta - d]) {
        model.basis(e, &h.x, top_k, basis);
    }
    let [basis, fastest, plus, minus] = &b;
    let info = |comps: &[Component], y: &[C64]| {
        eta_information(basis, plus, minus, d, comps, y).unwrap_or(0.0)
    };
    let cand = candidates(h.phases, bins);
    let j = h.x.len();
    let white = AreaErrors::white(j);
    let errors = if h.errors.len() == j {
        &h.errors
    } else {
        &white
    };
    let mut none: Aliases = vec![Vec::new(); bins];
    // The fullest model's noise per bin sample and unit of the errors'
    // shape Σ: E|residual|² = v tr((I - P) Σ) (for white errors σ²/N).
    let (mut r_full, mut dof) = (0.0, 0.0);
    for (m, y) in (1..=bins).zip(data) {
        let comps = components(&cand, m);
        if j < 3 * 2 * comps.len() {
            return none;
        }
        match fit_bin(basis, &comps, y) {
            Some(fit) => {
                r_full += fit.r;
                dof += errors.residual_trace(&orthonormal_columns(basis, &comps, j));
            }
            None => return none,
        }
    }
    // Nearly exact data leave only the model's own misfit (second-order
    // terms), which an alias would merely spread: a floor far below any
    // measured noise.
    let floor = (NOISE_FLOOR * NOISE_FLOOR) * h.power() / (bins * j) as f64;
    let v = (r_full / dof).max(floor);
    if v.is_nan() || v <= 0.0 || dof <= 0.0 {
        return none;
    }
    for (m, y) in (1..=bins).zip(data) {
        let mut chosen: Vec<Component> = Vec::new();
        let own_info = info(&components(&none, m), y);
        loop {
            let mut base = components(&none, m);
            base.extend(chosen.iter().copied());
            let best = cand[m - 1]
                .iter()
                .filter(|c| !chosen.contains(c))
                .filter_map(|&c| {
                    let mut comps = base.clone();
                    comps.push(c);
                    let apart = inflation(fastest, &comps, j) <= MAX_INFLATION
                        && info(&comps, y) >= INFO_KEPT * own_info;
                    apart
                        .then(|| excess(basis, &base, c, y, errors).map(|t| (c, t)))
                        .flatten()
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                // Significant against the noise of the fullest model.
                Some((c, t)) if 2.0 * t / v > CHI2_4_999 => chosen.push(c),
                _ => break,
            }
        }
        none[m - 1] = chosen;
    }
    none
}

/// What adding `alias` to the components `base` explains of `y`, against
/// what errors of shape Σ would: zᴴ (UᴴΣU)⁻¹ z for U the alias's columns
/// made orthonormal to the base's and z = Uᴴ y. For white errors it is the
/// fall of the squared residual; under errors of unit size 2·it is χ² with
/// four degrees of freedom. Errors shared along the segment put much of
/// their power into the smooth shapes an alias has, so white noise's
/// measure would take such errors for an alias.
fn excess(
    basis: &Basis,
    base: &[Component],
    alias: Component,
    y: &[C64],
    errors: &AreaErrors,
) -> Option<f64> {
    let n = y.len();
    let kept = orthonormal_columns(basis, base, n).len();
    let mut comps = base.to_vec();
    comps.push(alias);
    let all = orthonormal_columns(basis, &comps, n);
    let u = &all[kept..];
    if u.is_empty() {
        return None;
    }
    let p = u.len();
    let z = DVector::<C64>::from_iterator(
        p,
        u.iter()
            .map(|c| c.iter().zip(y).map(|(a, b)| a.conj() * b).sum()),
    );
    let su: Vec<Vec<C64>> = u.iter().map(|c| errors.apply(c)).collect();
    let m = DMatrix::<C64>::from_fn(p, p, |i, k| {
        u[i].iter().zip(&su[k]).map(|(a, b)| a.conj() * b).sum()
    });
    let x = m.cholesky()?.solve(&z);
    let t = z.iter().zip(x.iter()).map(|(a, b)| (a.conj() * b).re).sum();
    Some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidates_are_the_first_images() {
        let c = candidates(10, 4);
        let ks = |m: usize| c[m - 1].iter().map(|c| (c.k, c.conj)).collect::<Vec<_>>();
        assert_eq!(ks(1), vec![(9, true)]);
        assert_eq!(ks(4), vec![(6, true)]);
        assert_eq!(highest(&c, 4), 9);
        // 20 phases: 11..=19; an even count loses its Nyquist harmonic.
        assert_eq!(highest(&candidates(20, 9), 9), 19);
        assert!(candidates(20, 9).iter().all(|a| a.len() == 1));
    }

    /// Bin 1 of 20 phases holding harmonic 1 and a conjugated harmonic 19:
    /// the fit with the alias recovers both exactly, and the test picks it
    /// (at 2 m/s its shape over 10 cm is far from the bin's own); at 5 m/s
    /// the shapes are alike and it is left out.
    #[test]
    fn an_alias_is_found_and_separated() {
        let model = WaveModel {
            omega: std::f64::consts::TAU,
            u: 20.0,
        };
        let x: Vec<f64> = (0..=100).map(|j| -5.0 + 0.1 * j as f64).collect();
        let eta = 1.0 / (200.0f64 * 200.0);
        let mut basis = Basis::default();
        model.basis(eta, &x, 29, &mut basis);
        let mut coefs = vec![[C64::new(0.0, 0.0); 2]; 29];
        coefs[0] = [C64::new(0.3, 0.1), C64::new(-0.01, 0.02)];
        coefs[18] = [C64::new(0.01, -0.02), C64::new(0.002, 0.003)];
        let comps = [
            Component { k: 1, conj: false },
            Component { k: 19, conj: true },
        ];
        let y: Vec<C64> = (0..x.len())
            .map(|j| predict(&basis, &comps, &coefs, j))
            .collect();
        let fit = fit_bin(&basis, &comps, &y).unwrap();
        let mut lean = vec![[C64::new(0.0, 0.0); 2]; 29];
        let r = fit_into(&basis, &comps, &y, &mut lean).unwrap();
        assert!((r - fit.r).abs() <= 1e-12 * (1.0 + fit.r));
        for (a, b) in [(lean[0], fit.coefs[0]), (lean[18], fit.coefs[1])] {
            assert!((a[0] - b[0]).norm() + (a[1] - b[1]).norm() < 1e-12);
        }
        let n = x.len();
        assert!(inflation(&basis, &comps, n) < MAX_INFLATION);
        for (got, want) in fit.coefs.iter().zip([coefs[0], coefs[18]]) {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).norm() < 1e-9, "{g} vs {w}");
            }
        }
        // With small noise the selection keeps the alias in bin 1 only.
        let noisy: Vec<Vec<C64>> = (1..=9)
            .map(|m| {
                (0..x.len())
                    .map(|j| {
                        let e = C64::new(
                            1e-4 * ((j * 7 + m * 3) as f64).sin(),
                            1e-4 * ((j * 5 + m * 11) as f64).cos(),
                        );
                        if m == 1 { y[j] + e } else { e }
                    })
                    .collect()
            })
            .collect();
        let h = Harmonics {
            omega: model.omega,
            phases: 20,
            x: x.clone(),
            center: 5.0,
            s0: vec![4.0; x.len()],
            sk: noisy.clone(),
            window: crate::engine::window::TemporalWindow::instant(1.0),
            phase_bins: noisy.len(),
            errors: super::super::covariance::AreaErrors::white(x.len()),
        };
        let sel = select(&h, &model, eta, eta, &noisy);
        assert_eq!(sel[0], vec![Component { k: 19, conj: true }]);
        assert!(sel[1..].iter().all(Vec::is_empty), "{sel:?}");
        // The same alias at 5 m/s: nearly collinear with the bin's waves.
        model.basis(1.0 / (500.0f64 * 500.0), &x, 29, &mut basis);
        assert!(inflation(&basis, &comps, n) > 10.0 * MAX_INFLATION);
    }
}
