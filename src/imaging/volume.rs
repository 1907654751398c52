//! Pixels into HU along a [`StudyLayout`]. HU are held as i16 (CT values
//! span -1024..3071 and are integers after rescaling): a 10-phase
//! 150 x 512 x 512 study is 786 MB, half of what f32 would take. A phase can
//! be loaded alone, so a consumer that works phase by phase never holds more
//! than one.

use std::path::PathBuf;

use dicom_pixeldata::{ConvertOptions, ModalityLutOption, PixelDecoder};

use super::layout::{Geometry, SliceRef, StudyLayout, dot};

#[derive(Debug, thiserror::Error)]
pub enum VolumeError {
    #[error("the study cannot be assembled: {0}")]
    Incomplete(String),
    #[error("instance {0} is indexed but its file is missing")]
    MissingFile(String),
    #[error("instance {uid}: {message}")]
    Decode { uid: String, message: String },
}

/// Phase x slice x row x column, HU.
#[derive(Debug, Clone)]
pub struct Volume4D {
    pub geometry: Geometry,
    /// Cardiac phase of each volume, percent of R-R.
    pub phases_percent: Vec<f64>,
    /// Patient position (mm) of the first pixel of each slice.
    pub slice_positions_mm: Vec<[f64; 3]>,
    pub slices: usize,
    pub rows: usize,
    pub columns: usize,
    pub hu: Vec<i16>,
}

impl Volume4D {
    /// Loads every phase. `locate` maps a SOP Instance UID to its file.
    pub fn load(layout: &StudyLayout, locate: &Locate<'_>) -> Result<Self, VolumeError> {
        let geometry = complete_geometry(layout)?;
        let (slices, rows, columns) = (
            layout.slices_per_phase(),
            geometry.rows as usize,
            geometry.columns as usize,
        );
        let mut hu = Vec::with_capacity(layout.phases.len() * slices * rows * columns);
        for k in 0..layout.phases.len() {
            hu.extend(load_phase(layout, k, locate)?);
        }
        Ok(Self {
            slice_positions_mm: layout.phases[0]
                .slices
                .iter()
                .map(|s| s.position_mm)
                .collect(),
            phases_percent: layout.phases.iter().map(|p| p.percent).collect(),
            geometry,
            slices,
            rows,
            columns,
            hu,
        })
    }

    pub fn phase(&self, k: usize) -> &[i16] {
        let n = self.slices * self.rows * self.columns;
        &self.hu[k * n..(k + 1) * n]
    }

    pub fn voxel(&self, phase: usize, slice: usize, row: usize, column: usize) -> i16 {
        self.hu[((phase * self.slices + slice) * self.rows + row) * self.columns + column]
    }

    /// Patient coordinates (mm) of a voxel centre.
    pub fn position_mm(&self, slice: usize, row: usize, column: usize) -> [f64; 3] {
        let o = self.geometry.orientation;
        let [dr, dc] = self.geometry.pixel_spacing_mm;
        let p = self.slice_positions_mm[slice];
        let (c, r) = (column as f64 * dc, row as f64 * dr);
        [
            p[0] + o[0] * c + o[3] * r,
            p[1] + o[1] * c + o[4] * r,
            p[2] + o[2] * c + o[5] * r,
        ]
    }

    /// Position of a slice along the slice normal, mm.
    pub fn slice_offset_mm(&self, slice: usize) -> f64 {
        dot(self.slice_positions_mm[slice], self.geometry.normal)
    }
}

fn complete_geometry(layout: &StudyLayout) -> Result<Geometry, VolumeError> {
    if let Some(p) = layout.problems.iter().find(|p| p.blocking) {
        return Err(VolumeError::Incomplete(p.detail.clone()));
    }
    match (&layout.geometry, layout.phases.is_empty()) {
        (Some(g), false) => Ok(g.clone()),
        _ => Err(VolumeError::Incomplete("no image slices".into())),
    }
}

/// One phase, slice x row x column, HU.
pub fn load_phase(
    layout: &StudyLayout,
    k: usize,
    locate: &Locate<'_>,
) -> Result<Vec<i16>, VolumeError> {
    let geometry = complete_geometry(layout)?;
    let phase = layout
        .phases
        .get(k)
        .ok_or_else(|| VolumeError::Incomplete(format!("no phase {k}")))?;
    decode(&phase.slices, &geometry, locate)
}

/// Maps a SOP Instance UID to its file (shared by the decoding threads).
pub type Locate<'a> = dyn Fn(&str) -> Option<PathBuf> + Sync + 'a;

/// The given slices, in order, row x column each, HU: decoded by up to
/// DECODE_THREADS threads, each filling its own run of slices of the one
/// output (so the phase is held once).
fn decode(
    slices: &[SliceRef],
    geometry: &Geometry,
    locate: &Locate<'_>,
) -> Result<Vec<i16>, VolumeError> {
    let plane = geometry.rows as usize * geometry.columns as usize;
    let mut out = vec![0i16; slices.len() * plane];
    if plane == 0 || slices.is_empty() {
        return Ok(out);
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, DECODE_THREADS);
    let per = slices.len().div_ceil(threads);
    std::thread::scope(|scope| {
        let jobs: Vec<_> = slices
            .chunks(per)
            .zip(out.chunks_mut(per * plane))
            .map(|(run, dst)| scope.spawn(move || decode_into(run, plane, dst, locate)))
            .collect();
        jobs.into_iter().try_for_each(|j| {
            j.join()
                .unwrap_or_else(|_| Err(VolumeError::Incomplete("a decoding thread failed".into())))
        })
    })?;
    Ok(out)
}

/// Threads that decode one phase.
const DECODE_THREADS: usize = 4;

/// Decodes `slices` into `out` (slices x plane).
fn decode_into(
    slices: &[SliceRef],
    plane: usize,
    out: &mut [i16],
    locate: &Locate<'_>,
) -> Result<(), VolumeError> {
    let options = ConvertOptions::new().with_modality_lut(ModalityLutOption::None);
    // Frames of one multi-frame object are neighbours: keep it open.
    let mut open: Option<(String, dicom_object::DefaultDicomObject)> = None;
    for (s, dst) in slices.iter().zip(out.chunks_mut(plane)) {
        let uid = &s.sop_instance_uid;
        let decode_err = |message: String| VolumeError::Decode {
            uid: uid.clone(),
            message,
        };
        if open.as_ref().is_none_or(|(u, _)| u != uid) {
            let path = locate(uid).ok_or_else(|| VolumeError::MissingFile(uid.clone()))?;
            let obj = dicom_object::open_file(&path).map_err(|e| decode_err(e.to_string()))?;
            open = Some((uid.clone(), obj));
        }
        let obj = &open
            .as_ref()
            .ok_or_else(|| decode_err("not opened".into()))?
            .1;
        let px = obj
            .decode_pixel_data_frame(s.frame)
            .map_err(|e| decode_err(e.to_string()))?;
        // Stored values (8 or 16 bits, signed or not) fit an i32 exactly.
        let raw: Vec<i32> = px
            .to_vec_frame_with_options(0, &options)
            .map_err(|e| decode_err(e.to_string()))?;
        if raw.len() != plane {
            return Err(decode_err(format!(
                "{} pixels decoded, {plane} expected",
                raw.len()
            )));
        }
        rescale_into(dst, &raw, s.rescale_slope, s.rescale_intercept);
    }
    Ok(())
}

/// HU from stored values: round(v slope + intercept), clamped to i16. With
/// slope 1 and a whole intercept (what CT writes) that is an integer sum,
/// equal to the floating point result and several times faster over the
/// 2.6e8 pixels of a whole-aorta study.
fn rescale_into(dst: &mut [i16], raw: &[i32], slope: f64, intercept: f64) {
    let (lo, hi) = (i32::from(i16::MIN), i32::from(i16::MAX));
    if slope == 1.0 && intercept.fract() == 0.0 && intercept.abs() <= 1e6 {
        let b = intercept as i32;
        for (o, &v) in dst.iter_mut().zip(raw) {
            *o = (v + b).clamp(lo, hi) as i16;
        }
    } else {
        for (o, &v) in dst.iter_mut().zip(raw) {
            *o = (f64::from(v) * slope + intercept)
                .round()
                .clamp(f64::from(lo), f64::from(hi)) as i16;
        }
    }
}

/// One slice of one phase, row x column, HU.
pub fn load_slice(
    layout: &StudyLayout,
    phase: usize,
    slice: usize,
    locate: &Locate<'_>,
) -> Result<Vec<i16>, VolumeError> {
    let geometry = complete_geometry(layout)?;
    let s = layout
        .phases
        .get(phase)
        .ok_or_else(|| VolumeError::Incomplete(format!("no phase {phase}")))?
        .slices
        .get(slice)
        .ok_or_else(|| VolumeError::Incomplete(format!("no slice {slice}")))?;
    decode(std::slice::from_ref(s), &geometry, locate)
}

#[cfg(test)]
mod tests {
    use super::rescale_into;

    /// Both paths give round(v slope + intercept) clamped to i16, on every
    /// 16-bit stored value, signed and unsigned.
    #[test]
    fn stored_values_become_hu_as_the_rescale_says() {
        let raw: Vec<i32> = (-32768..=65535).collect();
        let mut out = vec![0i16; raw.len()];
        for (slope, intercept) in [
            (1.0, -1024.0),
            (1.0, 0.0),
            (1.0, 0.5),
            (0.5, -1024.0),
            (2.5, 3.25),
        ] {
            rescale_into(&mut out, &raw, slope, intercept);
            for (&v, &o) in raw.iter().zip(&out) {
                let want = (f64::from(v) * slope + intercept)
                    .round()
                    .clamp(-32768.0, 32767.0);
                assert_eq!(f64::from(o), want, "{v} x {slope} + {intercept}");
            }
        }
    }
}
