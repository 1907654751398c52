//! The DICOM JSON model (PS3.18 annex F) of a stored instance's header, and
//! the attributes the QIDO-RS index keeps as columns. Bulk data is left
//! out: the header is read up to Pixel Data, and other binary values larger
//! than [`MAX_INLINE_BINARY`] are omitted.

use std::path::Path;

use base64::Engine;
use dicom_core::value::{PrimitiveValue, Value as DValue};
use dicom_core::{Tag, VR};
use dicom_dictionary_std::tags;
use dicom_object::{InMemDicomObject, OpenFileOptions};
use serde_json::{Map, Value, json};

pub const MAX_INLINE_BINARY: usize = 4096;
/// Sequences nested deeper than this are cut (a hostile file's recursion).
const MAX_DEPTH: usize = 16;

/// The tag as DICOM JSON names it: 8 upper-case hex digits.
pub fn tag_key(tag: Tag) -> String {
    format!("{:04X}{:04X}", tag.group(), tag.element())
}

fn trim(s: &str) -> &str {
    s.trim_end_matches(['\0', ' '])
}

fn number_values(p: &PrimitiveValue) -> Vec<Value> {
    let finite = |x: f64| serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number);
    match p {
        PrimitiveValue::U8(v) => v.iter().map(|x| json!(x)).collect(),
        PrimitiveValue::I16(v) => v.iter().map(|x| json!(x)).collect(),
        PrimitiveValue::U16(v) => v.iter().map(|x| json!(x)).collect(),
        PrimitiveValue::I32(v) => v.iter().map(|x| json!(x)).collect(),
        PrimitiveValue::U32(v) => v.iter().map(|x| json!(x)).collect(),
        PrimitiveValue::I64(v) => v.iter().map(|x| json!(x)).collect(),
        PrimitiveValue::U64(v) => v.iter().map(|x| json!(x)).collect(),
        PrimitiveValue::F32(v) => v.iter().map(|x| finite(f64::from(*x))).collect(),
        PrimitiveValue::F64(v) => v.iter().map(|x| finite(*x)).collect(),
        other => values_of(other)
            .into_iter()
            .map(|s| {
                let s = s.trim();
                s.parse::<i64>()
                    .map(|i| json!(i))
                    .or_else(|_| s.parse::<f64>().map(finite))
                    .unwrap_or(Value::Null)
            })
            .collect(),
    }
}

/// The values of a text element, split at backslashes whether the parser
/// split them already (as read from a file) or not (as built in memory).
fn values_of(p: &PrimitiveValue) -> Vec<String> {
    p.to_multi_str()
        .iter()
        .flat_map(|s| s.split('\\').map(str::to_owned).collect::<Vec<_>>())
        .collect()
}

fn person_name(s: &str) -> Value {
    let mut o = Map::new();
    for (key, part) in ["Alphabetic", "Ideographic", "Phonetic"]
        .iter()
        .zip(s.split('='))
    {
        let part = trim(part);
        if !part.is_empty() {
            o.insert((*key).to_owned(), json!(part));
        }
    }
    Value::Object(o)
}

fn primitive(vr: VR, p: &PrimitiveValue) -> Option<Value> {
    if matches!(p, PrimitiveValue::Empty) {
        return None;
    }
    let values: Vec<Value> = match vr {
        VR::OB | VR::OD | VR::OF | VR::OL | VR::OV | VR::OW | VR::UN => {
            let bytes = p.to_bytes();
            if bytes.len() > MAX_INLINE_BINARY {
                return Some(Value::Null);
            }
            return Some(json!(
                base64::engine::general_purpose::STANDARD.encode(bytes.as_ref())
            ));
        }
        VR::IS | VR::DS | VR::SS | VR::US | VR::SL | VR::UL | VR::SV | VR::UV | VR::FL | VR::FD => {
            number_values(p)
        }
        VR::AT => match p {
            PrimitiveValue::Tags(t) => t.iter().map(|t| json!(tag_key(*t))).collect(),
            _ => return None,
        },
        VR::PN => values_of(p).into_iter().map(|s| person_name(&s)).collect(),
        VR::LT | VR::ST | VR::UT | VR::UR => vec![json!(trim(&p.to_str()))],
        _ => values_of(p)
            .into_iter()
            .map(|s| {
                let s = s.trim_end_matches('\0').trim();
                if s.is_empty() { Value::Null } else { json!(s) }
            })
            .collect(),
    };
    if values.is_empty() || values.iter().all(Value::is_null) {
        None
    } else {
        Some(Value::Array(values))
    }
}

/// One data set in the DICOM JSON model.
pub fn dataset(obj: &InMemDicomObject) -> Map<String, Value> {
    dataset_at(obj, 0)
}

fn dataset_at(obj: &InMemDicomObject, depth: usize) -> Map<String, Value> {
    let mut out = Map::new();
    for e in obj.iter() {
        let tag = e.header().tag;
        if tag.group() == 0x0002 || tag.element() == 0 || tag == tags::PIXEL_DATA {
            continue;
        }
        let vr = e.vr();
        let mut attr = Map::new();
        attr.insert("vr".into(), json!(vr.to_string()));
        match e.value() {
            DValue::Primitive(p) => match primitive(vr, p) {
                // A binary value too large to inline: left out with the bulk data.
                Some(Value::Null) => continue,
                Some(v @ Value::String(_)) => {
                    attr.insert("InlineBinary".into(), v);
                }
                Some(v) => {
                    attr.insert("Value".into(), v);
                }
                None => {}
            },
            DValue::Sequence(seq) => {
                if depth < MAX_DEPTH && !seq.items().is_empty() {
                    let items: Vec<Value> = seq
                        .items()
                        .iter()
                        .map(|i| Value::Object(dataset_at(i, depth + 1)))
                        .collect();
                    attr.insert("Value".into(), Value::Array(items));
                }
            }
            DValue::PixelSequence(_) => continue,
        }
        out.insert(tag_key(tag), Value::Object(attr));
    }
    out
}

/// Reads a stored file's header (everything before Pixel Data) as DICOM JSON.
pub fn read_header(path: &Path) -> Result<Map<String, Value>, dicom_object::ReadError> {
    let obj = OpenFileOptions::new()
        .read_until(tags::PIXEL_DATA)
        .open_file(path)?;
    Ok(dataset(&obj))
}

/// The first value of an attribute of a DICOM JSON data set, as text
/// (a person name's alphabetic form).
pub fn first_text(ds: &Map<String, Value>, tag: Tag) -> Option<String> {
    let v = ds.get(&tag_key(tag))?.get("Value")?.get(0)?;
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        Value::Object(o) => o.get("Alphabetic")?.as_str().map(str::to_owned),
        _ => None,
    }
}

pub fn first_int(ds: &Map<String, Value>, tag: Tag) -> Option<i64> {
    let v = ds.get(&tag_key(tag))?.get("Value")?.get(0)?;
    v.as_i64().or_else(|| v.as_f64().map(|f| f as i64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dicom_core::DataElement;

    #[test]
    fn values_follow_the_json_model() {
        let item = InMemDicomObject::from_element_iter([DataElement::new(
            tags::CODE_VALUE,
            VR::SH,
            PrimitiveValue::from("T-1234"),
        )]);
        let obj = InMemDicomObject::from_element_iter([
            DataElement::new(
                tags::PATIENT_NAME,
                VR::PN,
                PrimitiveValue::from("Doe^Jane=ド^ジ "),
            ),
            DataElement::new(
                tags::IMAGE_TYPE,
                VR::CS,
                PrimitiveValue::from("ORIGINAL\\PRIMARY"),
            ),
            DataElement::new(tags::SLICE_THICKNESS, VR::DS, PrimitiveValue::from("1.25 ")),
            DataElement::new(tags::SERIES_NUMBER, VR::IS, PrimitiveValue::from("7")),
            DataElement::new(tags::ROWS, VR::US, PrimitiveValue::from(512u16)),
            DataElement::new(tags::STUDY_DATE, VR::DA, PrimitiveValue::from("")),
            DataElement::new(
                tags::FRAME_INCREMENT_POINTER,
                VR::AT,
                PrimitiveValue::Tags(vec![tags::FRAME_TIME].into()),
            ),
            DataElement::new(
                tags::ANATOMIC_REGION_SEQUENCE,
                VR::SQ,
                DValue::Sequence(dicom_core::value::DataSetSequence::from(vec![item])),
            ),
            DataElement::new(
                Tag(0x0009, 0x1010),
                VR::OB,
                PrimitiveValue::U8(vec![1u8, 2, 3].into()),
            ),
            DataElement::new(
                Tag(0x0009, 0x1011),
                VR::OB,
                PrimitiveValue::U8(vec![0u8; 10_000].into()),
            ),
        ]);
        let ds = Value::Object(dataset(&obj));
        assert_eq!(
            ds["00100010"],
            json!({"vr": "PN", "Value": [{"Alphabetic": "Doe^Jane", "Ideographic": "ド^ジ"}]})
        );
        assert_eq!(ds["00080008"]["Value"], json!(["ORIGINAL", "PRIMARY"]));
        assert_eq!(ds["00180050"]["Value"], json!([1.25]));
        assert_eq!(ds["00200011"]["Value"], json!([7]));
        assert_eq!(ds["00280010"]["Value"], json!([512]));
        assert_eq!(ds["00080020"], json!({"vr": "DA"}));
        assert_eq!(ds["00280009"]["Value"], json!(["00181063"]));
        assert_eq!(
            ds["00082218"]["Value"][0]["00080100"]["Value"],
            json!(["T-1234"])
        );
        assert_eq!(ds["00091010"]["InlineBinary"], json!("AQID"));
        assert!(ds.get("00091011").is_none(), "bulk data left out");
    }
}
