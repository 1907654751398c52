//! DICOM DIMSE (PS3.7, PS3.8) over the DICOM upper layer of `dicom-ul`:
//! a C-ECHO and C-STORE service class provider that stores through the same
//! [`Archive`](crate::service::storage::archive::Archive) as STOW-RS ([`scp`]), and a small
//! C-STORE service class user that sends stored files to a peer ([`scu`]).
//!
//! - [`accept`]: the acceptor's side of an association, on TCP or TLS.
//! - [`access`]: which calling AE titles and hosts may associate.
//! - [`command`]: the DIMSE command sets, encoded and decoded.

pub(crate) mod accept;
pub(crate) mod access;
pub mod command;
pub(crate) mod scp;
pub(crate) mod scu;

pub use scp::part10_header;

use dicom_dictionary_std::uids;
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;

pub use access::{AccessError, AllowList, check_ae_title};
pub use scp::{ScpConfig, ScpListener};
pub use scu::{DimseError, Peer, StoreOutcome, send};

/// Storage SOP classes the SCP accepts: the CT and MR images a 4D study is
/// made of, and what a PACS sends beside them (secondary captures, reports,
/// presentation states), which the archive stores without using.
pub const STORAGE_CLASSES: &[&str] = &[
    uids::CT_IMAGE_STORAGE,
    uids::ENHANCED_CT_IMAGE_STORAGE,
    uids::LEGACY_CONVERTED_ENHANCED_CT_IMAGE_STORAGE,
    uids::MR_IMAGE_STORAGE,
    uids::ENHANCED_MR_IMAGE_STORAGE,
    uids::LEGACY_CONVERTED_ENHANCED_MR_IMAGE_STORAGE,
    uids::SECONDARY_CAPTURE_IMAGE_STORAGE,
    uids::MULTI_FRAME_SINGLE_BIT_SECONDARY_CAPTURE_IMAGE_STORAGE,
    uids::MULTI_FRAME_GRAYSCALE_BYTE_SECONDARY_CAPTURE_IMAGE_STORAGE,
    uids::MULTI_FRAME_GRAYSCALE_WORD_SECONDARY_CAPTURE_IMAGE_STORAGE,
    uids::MULTI_FRAME_TRUE_COLOR_SECONDARY_CAPTURE_IMAGE_STORAGE,
    uids::DIGITAL_X_RAY_IMAGE_STORAGE_FOR_PRESENTATION,
    uids::GRAYSCALE_SOFTCOPY_PRESENTATION_STATE_STORAGE,
    uids::BASIC_TEXT_SR_STORAGE,
    uids::ENHANCED_SR_STORAGE,
    uids::COMPREHENSIVE_SR_STORAGE,
    uids::COMPREHENSIVE3_DSR_STORAGE,
    uids::KEY_OBJECT_SELECTION_DOCUMENT_STORAGE,
    uids::X_RAY_RADIATION_DOSE_SR_STORAGE,
    uids::ENCAPSULATED_PDF_STORAGE,
    uids::SEGMENTATION_STORAGE,
    uids::RAW_DATA_STORAGE,
];

/// Transfer syntaxes whose data sets the archive reads and whose pixel data
/// it decodes (implicit and explicit VR little endian, and the compressed
/// ones the pixel codecs built in handle); the others are not negotiated.
pub fn transfer_syntaxes() -> Vec<&'static str> {
    let mut out: Vec<&'static str> = TransferSyntaxRegistry
        .iter()
        .filter(|ts| !ts.is_unsupported() && !ts.is_unsupported_pixel_encapsulation())
        .map(|ts| ts.uid())
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn negotiates_the_syntaxes_the_archive_decodes() {
        let ts = transfer_syntaxes();
        for uid in [
            "1.2.840.10008.1.2",      // implicit VR little endian
            "1.2.840.10008.1.2.1",    // explicit VR little endian
            "1.2.840.10008.1.2.5",    // RLE lossless
            "1.2.840.10008.1.2.4.50", // JPEG baseline
            "1.2.840.10008.1.2.4.70", // JPEG lossless SV1
            "1.2.840.10008.1.2.4.90", // JPEG 2000 lossless
        ] {
            assert!(ts.contains(&uid), "{uid} missing from {ts:?}");
        }
    }
}
