//! DIMSE command sets (PS3.7 section 9 and annex E): always implicit VR
//! little endian, with their group length computed on encoding.

use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::InMemDicomObject;
use dicom_transfer_syntax_registry::entries::IMPLICIT_VR_LITTLE_ENDIAN;

/// Command Field values (PS3.7 E.1).
pub const C_STORE_RQ: u16 = 0x0001;
pub const C_STORE_RSP: u16 = 0x8001;
pub const C_ECHO_RQ: u16 = 0x0030;
pub const C_ECHO_RSP: u16 = 0x8030;
/// Command Data Set Type: no data set follows.
const NO_DATA_SET: u16 = 0x0101;
/// The most bytes a command set may have (they are a few hundred).
pub const MAX_COMMAND_BYTES: usize = 64 * 1024;

/// C-STORE statuses (PS3.4 B.2.3, PS3.7 C).
pub mod status {
    pub const SUCCESS: u16 = 0x0000;
    pub const PROCESSING_FAILURE: u16 = 0x0110;
    pub const OUT_OF_RESOURCES: u16 = 0xA700;
    pub const DATA_SET_DOES_NOT_MATCH_SOP_CLASS: u16 = 0xA900;
    pub const CANNOT_UNDERSTAND: u16 = 0xC000;
}

/// A request received, reduced to what the SCP acts on.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    Echo {
        message_id: u16,
    },
    Store {
        message_id: u16,
        sop_class_uid: String,
        sop_instance_uid: String,
        has_data_set: bool,
    },
    /// Anything else (not negotiated here).
    Other {
        command_field: u16,
    },
}

/// A C-STORE response received by the SCU.
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    pub command_field: u16,
    pub message_id_being_responded_to: Option<u16>,
    pub status: u16,
    pub error_comment: Option<String>,
}

/// Why a command set cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    #[error("a command set of {0} bytes (at most {MAX_COMMAND_BYTES})")]
    TooLarge(usize),
    #[error("unreadable command set: {0}")]
    Unreadable(String),
    #[error("the command has no {0}")]
    Missing(&'static str),
}

fn read(bytes: &[u8]) -> Result<InMemDicomObject, CommandError> {
    if bytes.len() > MAX_COMMAND_BYTES {
        return Err(CommandError::TooLarge(bytes.len()));
    }
    InMemDicomObject::read_dataset_with_ts(bytes, &IMPLICIT_VR_LITTLE_ENDIAN.erased())
        .map_err(|e| CommandError::Unreadable(e.to_string()))
}

fn u16_of(
    obj: &InMemDicomObject,
    tag: dicom_core::Tag,
    name: &'static str,
) -> Result<u16, CommandError> {
    obj.element(tag)
        .ok()
        .and_then(|e| e.uint16().ok())
        .ok_or(CommandError::Missing(name))
}

fn uid_of(
    obj: &InMemDicomObject,
    tag: dicom_core::Tag,
    name: &'static str,
) -> Result<String, CommandError> {
    obj.element(tag)
        .ok()
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim_end_matches(['\0', ' ']).to_owned())
        .filter(|s| !s.is_empty())
        .ok_or(CommandError::Missing(name))
}

/// Decodes a request's command set.
pub fn parse_request(bytes: &[u8]) -> Result<Request, CommandError> {
    let obj = read(bytes)?;
    let command_field = u16_of(&obj, tags::COMMAND_FIELD, "Command Field")?;
    match command_field {
        C_ECHO_RQ => Ok(Request::Echo {
            message_id: u16_of(&obj, tags::MESSAGE_ID, "Message ID")?,
        }),
        C_STORE_RQ => Ok(Request::Store {
            message_id: u16_of(&obj, tags::MESSAGE_ID, "Message ID")?,
            sop_class_uid: uid_of(&obj, tags::AFFECTED_SOP_CLASS_UID, "Affected SOP Class UID")?,
            sop_instance_uid: uid_of(
                &obj,
                tags::AFFECTED_SOP_INSTANCE_UID,
                "Affected SOP Instance UID",
            )?,
            has_data_set: u16_of(&obj, tags::COMMAND_DATA_SET_TYPE, "Command Data Set Type")?
                != NO_DATA_SET,
        }),
        other => Ok(Request::Other {
            command_field: other,
        }),
    }
}

/// Decodes a response's command set.
pub fn parse_response(bytes: &[u8]) -> Result<Response, CommandError> {
    let obj = read(bytes)?;
    Ok(Response {
        command_field: u16_of(&obj, tags::COMMAND_FIELD, "Command Field")?,
        message_id_being_responded_to: u16_of(
            &obj,
            tags::MESSAGE_ID_BEING_RESPONDED_TO,
            "Message ID Being Responded To",
        )
        .ok(),
        status: u16_of(&obj, tags::STATUS, "Status")?,
        error_comment: obj
            .element(tags::ERROR_COMMENT)
            .ok()
            .and_then(|e| e.to_str().ok())
            .map(|s| s.trim_end_matches(['\0', ' ']).to_owned()),
    })
}

fn encode(elements: Vec<DataElement<InMemDicomObject>>) -> Vec<u8> {
    let obj = InMemDicomObject::command_from_element_iter(elements);
    let mut out = Vec::new();
    // Writing a few fixed elements to memory cannot fail.
    if let Err(e) = obj.write_dataset_with_ts(&mut out, &IMPLICIT_VR_LITTLE_ENDIAN.erased()) {
        tracing::error!(error = %e, "cannot encode a DIMSE command");
    }
    out
}

fn us(tag: dicom_core::Tag, v: u16) -> DataElement<InMemDicomObject> {
    DataElement::new(tag, VR::US, PrimitiveValue::from(v))
}

fn ui(tag: dicom_core::Tag, v: &str) -> DataElement<InMemDicomObject> {
    DataElement::new(tag, VR::UI, PrimitiveValue::from(v))
}

/// An Error Comment is LO: at most 64 characters.
fn comment(text: &str) -> String {
    text.chars()
        .filter(|c| c.is_ascii() && !c.is_ascii_control() && *c != '\\')
        .take(64)
        .collect()
}

pub fn echo_response(message_id: u16) -> Vec<u8> {
    encode(vec![
        ui(tags::AFFECTED_SOP_CLASS_UID, uids::VERIFICATION),
        us(tags::COMMAND_FIELD, C_ECHO_RSP),
        us(tags::MESSAGE_ID_BEING_RESPONDED_TO, message_id),
        us(tags::COMMAND_DATA_SET_TYPE, NO_DATA_SET),
        us(tags::STATUS, status::SUCCESS),
    ])
}

pub fn store_response(
    message_id: u16,
    sop_class_uid: &str,
    sop_instance_uid: &str,
    status: u16,
    error_comment: Option<&str>,
) -> Vec<u8> {
    let mut elements = vec![
        ui(tags::AFFECTED_SOP_CLASS_UID, sop_class_uid),
        us(tags::COMMAND_FIELD, C_STORE_RSP),
        us(tags::MESSAGE_ID_BEING_RESPONDED_TO, message_id),
        us(tags::COMMAND_DATA_SET_TYPE, NO_DATA_SET),
        us(tags::STATUS, status),
        ui(tags::AFFECTED_SOP_INSTANCE_UID, sop_instance_uid),
    ];
    if let Some(text) = error_comment {
        elements.push(DataElement::new(
            tags::ERROR_COMMENT,
            VR::LO,
            PrimitiveValue::from(comment(text)),
        ));
    }
    encode(elements)
}

pub fn store_request(message_id: u16, sop_class_uid: &str, sop_instance_uid: &str) -> Vec<u8> {
    encode(vec![
        ui(tags::AFFECTED_SOP_CLASS_UID, sop_class_uid),
        us(tags::COMMAND_FIELD, C_STORE_RQ),
        us(tags::MESSAGE_ID, message_id),
        us(tags::PRIORITY, 0),
        us(tags::COMMAND_DATA_SET_TYPE, 0x0000),
        ui(tags::AFFECTED_SOP_INSTANCE_UID, sop_instance_uid),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_store_request_and_its_response_round_trip() {
        let rq = store_request(7, uids::CT_IMAGE_STORAGE, "1.2.3.4");
        assert_eq!(
            parse_request(&rq).unwrap(),
            Request::Store {
                message_id: 7,
                sop_class_uid: uids::CT_IMAGE_STORAGE.into(),
                sop_instance_uid: "1.2.3.4".into(),
                has_data_set: true,
            }
        );
        let long = "x".repeat(100);
        let rsp = store_response(7, uids::CT_IMAGE_STORAGE, "1.2.3.4", 0xC000, Some(&long));
        let r = parse_response(&rsp).unwrap();
        assert_eq!(r.command_field, C_STORE_RSP);
        assert_eq!(r.message_id_being_responded_to, Some(7));
        assert_eq!(r.status, 0xC000);
        assert_eq!(r.error_comment.unwrap().len(), 64);
        let echo = parse_response(&echo_response(3)).unwrap();
        assert_eq!((echo.command_field, echo.status), (C_ECHO_RSP, 0));
    }

    #[test]
    fn bad_command_sets_are_errors() {
        assert!(parse_request(b"\x01\x02").is_err());
        assert!(parse_request(&vec![0u8; MAX_COMMAND_BYTES + 1]).is_err());
        let no_field = encode(vec![us(tags::MESSAGE_ID, 1)]);
        assert!(
            parse_request(&no_field)
                .unwrap_err()
                .to_string()
                .contains("Command Field")
        );
    }
}
