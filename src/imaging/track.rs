//! Following the lumen through the slices of one phase: the snake on a
//! slice starts from the contour of its neighbour, from the seed up and
//! down, until the lumen is lost or the stack ends.
//!
//! One way down a whole descending aorta is some 300 slices, and they
//! depend on each other. After the first phase the slices are cut into
//! runs of [`RUN_SLICES`]: a run starts from the previous phase's contour
//! at its first slice (the wall moves 1-3 mm between phases, well inside
//! the snake's reach from a contour shrunk to 0.7), so the runs go to
//! separate threads, and where a run does not join its predecessor (its
//! start is no round lumen, or the area jumps there) the predecessor is
//! followed on instead.

use std::sync::atomic::{AtomicUsize, Ordering};

use super::contour::{EdgeRead, LEAK_JUMP, MIN_CIRCULARITY, MeasureError, PhaseContours};
use super::contour::{SliceContour, Stop, Stops};
use super::filter::Plane;
use super::snake::{EdgeMap, Snake, centroid, circularity, polygon_area};

/// Slices of a run after the first phase. Fixed, not taken from the core
/// count, so a study gives the same contours on any machine.
const RUN_SLICES: usize = 48;
/// Threads that track one phase.
const TRACK_THREADS: usize = 4;

/// The snake on slice `k` from a start contour: the contour and its edge
/// read.
pub(super) type SnakeAt<'a> = dyn Fn(usize, &[[f64; 2]]) -> (SliceContour, EdgeRead) + Sync + 'a;

/// What was followed one way from the seed (or from a run's start).
#[derive(Default)]
pub(super) struct Followed {
    /// In order away from the seed; the seed's own contour is not in it.
    pub(super) run: Vec<SliceContour>,
    /// The slice where the lumen was lost, and why.
    pub(super) stop: Option<(usize, Stop)>,
    pub(super) reads: Vec<EdgeRead>,
}

/// Where one run starts and ends.
struct Run {
    /// 0: towards lower slice indices, 1: higher.
    way: usize,
    start: usize,
    /// The previous phase's contour at `start` (None: the run starts from
    /// this phase's seed contour).
    previous: Option<Vec<[f64; 2]>>,
    /// The next run's start, or the stop another phase found.
    until: Option<(usize, Stop)>,
}

/// Both ways from the seed's contour `c0` of one phase: [down, up] in
/// slice index. `stops` are where earlier phases lost the lumen (tracking
/// does not go past them); `previous` is the previous phase's contours.
pub(super) fn track_phase(
    c0: &SliceContour,
    nslices: usize,
    stops: &Stops,
    previous: Option<&PhaseContours>,
    bridge: Reach,
    snake_at: &SnakeAt<'_>,
) -> Result<[Followed; 2], MeasureError> {
    let runs = plan(c0.slice, nslices, stops, previous);
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, TRACK_THREADS);
    let done = in_parallel(runs.len(), threads, &|i| {
        follow_run(&runs[i], c0, nslices, bridge, snake_at)
    })?;
    let mut ways: [Vec<Option<Followed>>; 2] = [Vec::new(), Vec::new()];
    for (run, followed) in runs.iter().zip(done) {
        ways[run.way].push(followed);
    }
    let [down, up] = ways;
    let join = |way: usize, parts: Vec<Option<Followed>>| {
        join_runs(parts, c0, &mut |last: &SliceContour| {
            let reach = Reach {
                until: stops[way],
                ..bridge
            };
            follow(last, [-1, 1][way], nslices, reach, snake_at)
        })
    };
    Ok([join(0, down), join(1, up)])
}

/// The runs of a phase, each way in order away from the seed: one from the
/// seed, and after the first phase one more every [`RUN_SLICES`] where the
/// previous phase has a contour, short of the stops.
fn plan(seed: usize, nslices: usize, stops: &Stops, previous: Option<&PhaseContours>) -> Vec<Run> {
    let mut runs = Vec::new();
    for (way, dir) in [-1i64, 1].into_iter().enumerate() {
        let before_stop = |k: i64| stops[way].is_none_or(|(s, _)| (s as i64 - k) * dir > 0);
        let mut starts: Vec<(usize, Option<Vec<[f64; 2]>>)> = vec![(seed, None)];
        if let Some(prev) = previous {
            let mut k = seed as i64 + dir * RUN_SLICES as i64;
            while k >= 0 && k < nslices as i64 && before_stop(k) {
                let Ok(i) = prev.slices.binary_search_by_key(&(k as usize), |c| c.slice) else {
                    break;
                };
                starts.push((k as usize, Some(prev.slices[i].points_px.clone())));
                k += dir * RUN_SLICES as i64;
            }
        }
        let ends: Vec<Option<(usize, Stop)>> = starts
            .iter()
            .skip(1)
            .map(|(k, _)| Some((*k, Stop::LumenLost)))
            .chain([stops[way]])
            .collect();
        for ((start, previous), until) in starts.into_iter().zip(ends) {
            runs.push(Run {
                way,
                start,
                previous,
                until,
            });
        }
    }
    runs
}

/// One run: its start contour (from the previous phase's, tracked here;
/// None when that is not a round lumen) and what follows it.
fn follow_run(
    run: &Run,
    c0: &SliceContour,
    nslices: usize,
    bridge: Reach,
    snake_at: &SnakeAt<'_>,
) -> Option<Followed> {
    let dir = [-1, 1][run.way];
    let reach = Reach {
        until: run.until,
        ..bridge
    };
    let Some(init) = &run.previous else {
        return Some(follow(c0, dir, nslices, reach, snake_at));
    };
    let (first, read) = snake_at(run.start, &shrink(init, 0.7));
    if !first.converged || circularity(&first.points_px) < MIN_CIRCULARITY {
        return None;
    }
    let mut rest = follow(&first, dir, nslices, reach, snake_at);
    rest.run.insert(0, first);
    rest.reads.insert(0, read);
    Some(rest)
}

/// The runs of one way joined in order. A run that does not join (no
/// start contour, or the area jumps from its predecessor's last good
/// contour) is replaced by following on from that contour (`on`); bridged
/// contours after it are followed again.
fn join_runs(
    parts: Vec<Option<Followed>>,
    c0: &SliceContour,
    on: &mut dyn FnMut(&SliceContour) -> Followed,
) -> Followed {
    let mut out = Followed::default();
    for (i, part) in parts.into_iter().enumerate() {
        let good = out.run.iter().rposition(|c| !c.bridged);
        let last = good.map_or(c0, |g| &out.run[g]).clone();
        let joins = |f: &Followed| {
            f.run
                .first()
                .is_some_and(|c| (c.area_mm2 / last.area_mm2 - 1.0).abs() <= LEAK_JUMP)
        };
        // Following on goes to the end: the later runs are not needed.
        let (part, followed_on) = match part {
            Some(f) if i == 0 || joins(&f) => (f, false),
            _ => {
                out.run.truncate(good.map_or(0, |g| g + 1));
                (on(&last), true)
            }
        };
        let stop = part.stop;
        out.run.extend(part.run);
        out.reads.extend(part.reads);
        if stop.is_some() || followed_on {
            out.stop = stop;
            break;
        }
    }
    out
}

/// Runs `job(0..n)` on up to `threads` threads; the results in order.
fn in_parallel<T: Send>(
    n: usize,
    threads: usize,
    job: &(dyn Fn(usize) -> T + Sync),
) -> Result<Vec<T>, MeasureError> {
    let next = AtomicUsize::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                return done;
            }
            done.push((i, job(i)));
        }
    };
    let mut all =
        std::thread::scope(|scope| {
            let helpers: Vec<_> = (1..threads.min(n).max(1))
                .map(|_| scope.spawn(work))
                .collect();
            let mut all = work();
            for h in helpers {
                all.extend(h.join().map_err(|_| {
                    MeasureError::Segment("the segmentation of a phase failed".into())
                })?);
            }
            Ok::<_, MeasureError>(all)
        })?;
    all.sort_by_key(|(i, _)| *i);
    Ok(all.into_iter().map(|(_, t)| t).collect())
}

/// Why a contour does not continue the lumen from a predecessor of area
/// `prev_area`: its area jumps, or it is not a round lumen.
fn failure(c: &SliceContour, prev_area: f64) -> Option<Stop> {
    if (c.area_mm2 / prev_area - 1.0).abs() > LEAK_JUMP {
        Some(Stop::Branch)
    } else if !c.converged || circularity(&c.points_px) < MIN_CIRCULARITY {
        Some(Stop::LumenLost)
    } else {
        None
    }
}

/// How far following may look past slices where the contour left the
/// lumen, and the slice where it must stop.
#[derive(Debug, Clone, Copy)]
pub(super) struct Reach {
    pub(super) until: Option<(usize, Stop)>,
    /// Slices that may be bridged in a row (see [`bridge`]).
    pub(super) bridge: usize,
    /// Beyond this many slices in a row, a stretch that also adds more
    /// than [`LARGE_BRANCH_AREA`] to the area is a large branch.
    pub(super) large: usize,
}

/// The area a large branch's leak adds at its widest: the coeliac trunk
/// (radius 3.5 mm on a 12 mm lumen) adds 38-42 % over 6 mm of slices, a
/// side branch of up to 3 mm radius at most 28 % over 4 mm (anatomical
/// phantoms, 1 mm slices).
const LARGE_BRANCH_AREA: f64 = 1.33;

/// Follows the lumen from contour `c0` slice by slice in `dir`, until a
/// contour is not a round lumen or jumps in area (the slice and why are
/// returned), the stack ends, or it reaches `reach.until`. Slices where
/// the contour leaves the lumen for a stretch shorter than a side
/// branch's width are bridged: kept, flagged, and not followed from.
pub(super) fn follow(
    c0: &SliceContour,
    dir: i64,
    nslices: usize,
    reach: Reach,
    snake_at: &SnakeAt<'_>,
) -> Followed {
    let mut out = Followed::default();
    let (mut prev, mut prev_area) = (c0.points_px.clone(), c0.area_mm2);
    let mut k = c0.slice as i64 + dir;
    while k >= 0 && k < nslices as i64 {
        let ku = k as usize;
        if reach.until.is_some_and(|(j, _)| j == ku) {
            return out;
        }
        let (c, read) = snake_at(ku, &shrink(&prev, 0.8));
        if let Some(why) = failure(&c, prev_area) {
            match bridge(c, dir, nslices, reach, (&prev, prev_area), snake_at) {
                Bridged::Resumed(skipped, (good, read)) => {
                    k = good.slice as i64 + dir;
                    prev_area = good.area_mm2;
                    prev = good.points_px.clone();
                    out.run.extend(skipped);
                    out.run.push(good);
                    out.reads.push(read);
                    continue;
                }
                Bridged::Until(skipped) => {
                    out.run.extend(skipped);
                    return out;
                }
                Bridged::Lost => {
                    out.stop = Some((ku, why));
                    return out;
                }
            }
        }
        prev_area = c.area_mm2;
        prev = c.points_px.clone();
        out.run.push(c);
        out.reads.push(read);
        k += dir;
    }
    out
}

/// What lies past a contour that left the lumen.
enum Bridged {
    /// The lumen resumes: the flagged contours skipped, then the good one.
    Resumed(Vec<SliceContour>, (SliceContour, EdgeRead)),
    /// The run's end came first: the flagged contours up to it.
    Until(Vec<SliceContour>),
    /// No round lumen of the last good area within the bridge's reach.
    Lost,
}

/// The slices after `failed` (up to `reach.bridge` in all), each from the
/// last good contour `prev`, until one continues the lumen again: a small
/// side branch or a plaque takes the contour off the lumen over about its
/// own width, while the aorta goes on below it.
fn bridge(
    mut failed: SliceContour,
    dir: i64,
    nslices: usize,
    reach: Reach,
    (prev, prev_area): (&[[f64; 2]], f64),
    snake_at: &SnakeAt<'_>,
) -> Bridged {
    failed.bridged = true;
    let mut skipped = vec![failed];
    let init = shrink(prev, 0.8);
    let large = |skipped: &[SliceContour]| {
        skipped.len() > reach.large
            && skipped
                .iter()
                .any(|c| c.area_mm2 > LARGE_BRANCH_AREA * prev_area)
    };
    for _ in 1..=reach.bridge {
        let k = skipped.last().map_or(0, |c| c.slice) as i64 + dir;
        if k < 0 || k >= nslices as i64 {
            return Bridged::Lost;
        }
        if reach.until.is_some_and(|(j, _)| j == k as usize) {
            return Bridged::Until(skipped);
        }
        let (mut c, read) = snake_at(k as usize, &init);
        if failure(&c, prev_area).is_none() {
            if large(&skipped) {
                return Bridged::Lost;
            }
            return Bridged::Resumed(skipped, (c, read));
        }
        c.bridged = true;
        skipped.push(c);
    }
    Bridged::Lost
}

/// The snake on one slice, in a region around the start contour.
/// The contour of slice `index` (and its edge blur, px), from `init`.
pub(super) fn track_slice(
    snake: &Snake,
    slice: &[i16],
    index: usize,
    [rows, cols]: [usize; 2],
    spacing: [f64; 2],
    init: &[[f64; 2]],
) -> (SliceContour, EdgeRead) {
    let (mut r0, mut r1, mut c0, mut c1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in init {
        r0 = r0.min(p[0]);
        r1 = r1.max(p[0]);
        c0 = c0.min(p[1]);
        c1 = c1.max(p[1]);
    }
    let margin = (r1 - r0).max(c1 - c0).max(20.0) + 12.0;
    let ra = (r0 - margin).max(0.0) as usize;
    let rb = ((r1 + margin) as usize).min(rows - 1);
    let ca = (c0 - margin).max(0.0) as usize;
    let cb = ((c1 + margin) as usize).min(cols - 1);
    let region = Plane::crop(slice, cols, ra, ca, rb - ra + 1, cb - ca + 1);
    let local: Vec<[f64; 2]> = init
        .iter()
        .map(|p| [p[0] - ra as f64, p[1] - ca as f64])
        .collect();
    let smooth_px = snake.params().smooth_px;
    let smooth = super::filter::gaussian(&region, smooth_px);
    let levels = lumen_levels(&smooth, &local);
    let calcium_limit = levels.map(|(lumen, _)| CALCIUM_OVER_LUMEN * lumen);
    let raw = calcium_limit.is_some().then(|| region.clone());
    let edges = EdgeMap::from_smoothed(region, smooth, smooth_px, levels);
    let c = snake.run(&edges, &local);
    let calcium = match (&raw, calcium_limit) {
        (Some(s), Some(limit)) => calcium_beside(s, &c.points, limit, spacing[0]),
        _ => false,
    };
    let points_px: Vec<[f64; 2]> = c
        .points
        .iter()
        .map(|p| [p[0] + ra as f64, p[1] + ca as f64])
        .collect();
    (
        SliceContour {
            slice: index,
            area_mm2: polygon_area(&points_px).abs() * spacing[0] * spacing[1],
            points_px,
            converged: c.converged,
            bridged: false,
            calcium,
        },
        EdgeRead {
            sigma_px: c.edge_sigma_px,
            noise_bias: c.noise_bias,
        },
    )
}

/// Brighter than this many times the lumen's level is calcium (or bone):
/// contrast-filled blood is 250-500 HU, a calcified plaque 700-1500 HU.
const CALCIUM_OVER_LUMEN: f64 = 1.5;
/// Where a plaque is looked for, mm from the contour along its rays: from
/// inside it (the blur of a plaque draws the contour towards it) out to
/// the wall's thickness and a millimetre.
const CALCIUM_REACH_MM: [f64; 2] = [-1.5, 3.0];

/// Whether the slice `s` is brighter than `limit` near `contour` (along
/// each point's ray from the centroid, [`CALCIUM_REACH_MM`] about it, every
/// 0.5 mm): a calcified plaque on the wall, whose
/// blur changes the edge the snake finds as the lumen moves towards it
/// and away over the cycle (on anatomical phantoms, an area error shared
/// over centimetres five times what the noise leaves).
fn calcium_beside(s: &Plane, contour: &[[f64; 2]], limit: f64, px_mm: f64) -> bool {
    let c = centroid(contour);
    let [from, to] = CALCIUM_REACH_MM.map(|d| (d / 0.5).round() as i64);
    contour.iter().any(|p| {
        let (dy, dx) = (p[0] - c[0], p[1] - c[1]);
        let r = dy.hypot(dx);
        if r <= 0.0 {
            return false;
        }
        (from..=to).any(|i| {
            let d = 0.5 * i as f64 / px_mm / r;
            s.sample(p[0] + d * dy, p[1] + d * dx) > limit
        })
    })
}

/// Lumen level: the median inside the start contour (it starts inside);
/// surroundings: the region's 30th percentile (mostly tissue around a
/// vessel that fills a small part of it), both of the smoothed region.
/// None without contrast.
fn lumen_levels(s: &Plane, init: &[[f64; 2]]) -> Option<(f64, f64)> {
    let c = centroid(init);
    let inner: Vec<f64> = init
        .iter()
        .flat_map(|p| {
            [0.25, 0.5].map(|f| s.sample(c[0] + f * (p[0] - c[0]), c[1] + f * (p[1] - c[1])))
        })
        .collect();
    // The order statistic alone, without sorting the whole region.
    let quantile = |mut v: Vec<f64>, q: f64| {
        let k = ((v.len() - 1) as f64 * q) as usize;
        *v.select_nth_unstable_by(k, f64::total_cmp).1
    };
    let inside = quantile(inner, 0.5);
    let outside = quantile(s.data.iter().map(|&v| f64::from(v)).collect(), 0.3);
    (inside - outside > 80.0).then_some((inside, outside))
}

/// The contour scaled by `f` about its centroid.
pub(super) fn shrink(pts: &[[f64; 2]], f: f64) -> Vec<[f64; 2]> {
    let c = centroid(pts);
    pts.iter()
        .map(|p| [c[0] + f * (p[0] - c[0]), c[1] + f * (p[1] - c[1])])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::snake::SnakeParams;

    const SIZE: usize = 56;
    const SLICES: usize = 130;

    /// One phase: a lumen of radius `r` px (350 HU in 40 HU) whose centre
    /// drifts across the slices, shifted by `shift` px, blurred by a
    /// Gaussian of 1 px (an erf profile about sqrt(r² - 1), where a blurred
    /// disc of radius r keeps its area; 4 x 4 samples a pixel).
    fn phase(r: f64, shift: [f64; 2]) -> Vec<Vec<i16>> {
        let edge = (r * r - 1.0).sqrt();
        (0..SLICES)
            .map(|k| {
                let c = [
                    27.0 + shift[0] + 0.02 * k as f64,
                    28.0 + shift[1] - 0.015 * k as f64,
                ];
                let mut out = vec![0i16; SIZE * SIZE];
                for (i, v) in out.iter_mut().enumerate() {
                    let mut sum = 0.0;
                    for s in 0..16 {
                        let y = (i / SIZE) as f64 - 0.375 + 0.25 * (s / 4) as f64;
                        let x = (i % SIZE) as f64 - 0.375 + 0.25 * (s % 4) as f64;
                        let d = ((y - c[0]).powi(2) + (x - c[1]).powi(2)).sqrt();
                        sum += 0.5 * (1.0 + libm::erf((edge - d) / std::f64::consts::SQRT_2));
                    }
                    *v = (40.0 + 310.0 * sum / 16.0).round() as i16;
                }
                out
            })
            .collect()
    }

    fn track(
        images: &[Vec<i16>],
        seed: usize,
        previous: Option<&PhaseContours>,
        init: &[[f64; 2]],
    ) -> PhaseContours {
        let snake = Snake::new(SnakeParams::default());
        let snake_at = |k: usize, init: &[[f64; 2]]| {
            track_slice(&snake, &images[k], k, [SIZE, SIZE], [1.0, 1.0], init)
        };
        let (c0, _) = snake_at(seed, init);
        let reach = Reach {
            until: None,
            bridge: 10,
            large: 5,
        };
        let ways =
            track_phase(&c0, SLICES, &[None, None], previous, reach, &snake_at).expect("tracked");
        let mut slices = vec![c0];
        for w in ways {
            assert!(w.stop.is_none(), "the lumen was lost at {:?}", w.stop);
            slices.extend(w.run);
        }
        slices.sort_by_key(|c| c.slice);
        PhaseContours {
            phase_percent: 0.0,
            slices,
        }
    }

    /// A later phase tracked in runs that start from the previous phase's
    /// contours (the lumen moved 2 px and widened 5 %) covers every slice
    /// once, in order, each area within 1 % of the true disc's and within
    /// 0.2 % of what following slice by slice gives.
    #[test]
    fn runs_from_the_previous_phase_give_the_slice_by_slice_contours() {
        let seed = 10;
        let snake = Snake::new(SnakeParams::default());
        let start = snake.circle([27.2, 27.85], 3.0);
        let first = track(&phase(9.0, [0.0, 0.0]), seed, None, &start);
        let second_images = phase(9.45, [2.0, -1.0]);
        let start = shrink(&first.slices[seed].points_px, 0.7);
        let runs = plan(seed, SLICES, &[None, None], Some(&first));
        assert_eq!(
            runs.iter().map(|r| (r.way, r.start)).collect::<Vec<_>>(),
            [(0, 10), (1, 10), (1, 58), (1, 106)]
        );
        let in_runs = track(&second_images, seed, Some(&first), &start);
        let in_order = track(&second_images, seed, None, &start);
        let truth = std::f64::consts::PI * 9.45f64.powi(2);
        let slices: Vec<usize> = in_runs.slices.iter().map(|c| c.slice).collect();
        assert_eq!(slices, (0..SLICES).collect::<Vec<_>>());
        for (a, b) in in_runs.slices.iter().zip(&in_order.slices) {
            assert!(
                (a.area_mm2 / truth - 1.0).abs() < 0.01,
                "slice {}: {} px² against {truth}",
                a.slice,
                a.area_mm2
            );
            assert!(
                (a.area_mm2 / b.area_mm2 - 1.0).abs() < 0.002,
                "slice {}: {} in runs, {} in order",
                a.slice,
                a.area_mm2,
                b.area_mm2
            );
        }
    }

    fn contour(slice: usize, area_mm2: f64) -> SliceContour {
        SliceContour {
            slice,
            points_px: vec![[0.0, 0.0]],
            area_mm2,
            converged: true,
            bridged: false,
            calcium: false,
        }
    }

    fn part(slices: std::ops::Range<usize>, area: f64, stop: Option<usize>) -> Option<Followed> {
        Some(Followed {
            run: slices.map(|k| contour(k, area)).collect(),
            stop: stop.map(|k| (k, Stop::Branch)),
            reads: Vec::new(),
        })
    }

    /// Runs join where their first area continues their predecessor's;
    /// where it jumps, or a run has no start, the predecessor is followed
    /// on from its last contour and the later runs are dropped; a stop
    /// ends the way.
    #[test]
    fn a_run_that_does_not_join_is_followed_on_instead() {
        let c0 = contour(0, 100.0);
        let slices = |f: &Followed| f.run.iter().map(|c| c.slice).collect::<Vec<_>>();
        let mut calls = Vec::new();
        let mut on = |last: &SliceContour| {
            calls.push(last.slice);
            Followed {
                run: vec![contour(last.slice + 1, 101.0)],
                stop: Some((last.slice + 2, Stop::LumenLost)),
                reads: Vec::new(),
            }
        };
        let joined = join_runs(
            vec![
                part(1..4, 100.0, None),
                part(4..7, 110.0, None),
                part(7..9, 110.0, Some(9)),
            ],
            &c0,
            &mut on,
        );
        assert_eq!(slices(&joined), (1..9).collect::<Vec<_>>());
        assert_eq!(joined.stop.map(|s| s.0), Some(9));
        let jumped = join_runs(
            vec![
                part(1..4, 100.0, None),
                part(4..7, 130.0, None),
                part(7..9, 130.0, None),
            ],
            &c0,
            &mut on,
        );
        assert_eq!(slices(&jumped), [1, 2, 3, 4]);
        assert_eq!(jumped.stop.map(|s| s.0), Some(5));
        let unstarted = join_runs(vec![part(1..4, 100.0, None), None], &c0, &mut on);
        assert_eq!(slices(&unstarted), [1, 2, 3, 4]);
        let stopped = join_runs(
            vec![part(1..4, 100.0, Some(4)), part(4..7, 100.0, None)],
            &c0,
            &mut on,
        );
        assert_eq!(slices(&stopped), [1, 2, 3]);
        assert_eq!(calls, [3, 3]);
    }
}
