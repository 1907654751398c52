//! DICOM files as stored and sent: a file's data set and UIDs, the files
//! under a directory, a stopped server's stored instances compared with what
//! was sent, and a C-STORE association driven by hand (dicom-ul).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;

/// The data set of a Part 10 file: what follows the meta group, whose
/// length its first element (0002,0000) gives.
pub fn dataset_bytes(path: &Path) -> Vec<u8> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[128..132], b"DICM", "{}", path.display());
    assert_eq!(
        &b[132..138],
        &[2, 0, 0, 0, b'U', b'L'],
        "{}",
        path.display()
    );
    let group = u32::from_le_bytes(b[140..144].try_into().unwrap()) as usize;
    b[144 + group..].to_vec()
}

pub fn instance_uid(path: &Path) -> String {
    let obj = dicom_object::open_file(path).unwrap();
    obj.element(tags::SOP_INSTANCE_UID)
        .unwrap()
        .to_str()
        .unwrap()
        .trim_end_matches('\0')
        .to_owned()
}

pub fn transfer_syntax(path: &Path) -> String {
    let obj = dicom_object::open_file(path).unwrap();
    obj.meta().transfer_syntax().to_owned()
}

pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_under(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// The server's stored files by SOP Instance UID.
pub fn stored(data_dir: &Path) -> HashMap<String, PathBuf> {
    files_under(&data_dir.join("instances"))
        .into_iter()
        .map(|p| (instance_uid(&p), p))
        .collect()
}

/// Every sent file is stored once, with the same data set: byte for byte
/// when the transfer syntax was kept, element for element otherwise.
pub fn assert_same_instances(sent: &[PathBuf], stored: &HashMap<String, PathBuf>) {
    for f in sent {
        let uid = instance_uid(f);
        let s = stored
            .get(&uid)
            .unwrap_or_else(|| panic!("{} not stored", f.display()));
        if transfer_syntax(f) == transfer_syntax(s) {
            assert!(
                dataset_bytes(f) == dataset_bytes(s),
                "{} stored with other bytes",
                f.display()
            );
        } else {
            let a = dicom_object::open_file(f).unwrap().into_inner();
            let b = dicom_object::open_file(s).unwrap().into_inner();
            assert!(a == b, "{} stored with another data set", f.display());
        }
    }
}

/// An association for storing files like `sample` (its SOP class and
/// transfer syntax).
pub fn store_association(
    addr: SocketAddr,
    sample: &Path,
) -> dicom_ul::ClientAssociation<std::net::TcpStream> {
    let class = dicom_object::open_file(sample)
        .unwrap()
        .meta()
        .media_storage_sop_class_uid()
        .trim_end_matches('\0')
        .to_owned();
    dicom_ul::ClientAssociationOptions::new()
        .calling_ae_title("MODALITY")
        .called_ae_title("CTAFLOW")
        .with_presentation_context(class, vec![transfer_syntax(sample)])
        .establish(addr)
        .expect("an association")
}

/// One C-STORE on an open association: the command, the data set in P-DATA
/// PDUs of at most the acceptor's length, and the response's status.
pub fn store_on(
    association: &mut dicom_ul::ClientAssociation<std::net::TcpStream>,
    message_id: u16,
    path: &Path,
) -> u16 {
    use ctaflow::service::dimse::command;
    use dicom_ul::pdu::{PDataValue, PDataValueType, Pdu};
    let class = dicom_object::open_file(path)
        .unwrap()
        .meta()
        .media_storage_sop_class_uid()
        .trim_end_matches('\0')
        .to_owned();
    let context = association.presentation_contexts()[0].id;
    let pdv = |value_type, is_last, data| Pdu::PData {
        data: vec![PDataValue {
            presentation_context_id: context,
            value_type,
            is_last,
            data,
        }],
    };
    let cmd = command::store_request(message_id, &class, &instance_uid(path));
    association
        .send(&pdv(PDataValueType::Command, true, cmd))
        .unwrap();
    let data = dataset_bytes(path);
    let chunk = (association.acceptor_max_pdu_length() as usize - 6).clamp(1024, 1 << 20);
    let pieces: Vec<&[u8]> = data.chunks(chunk).collect();
    for (i, piece) in pieces.iter().enumerate() {
        let last = i + 1 == pieces.len();
        association
            .send(&pdv(PDataValueType::Data, last, piece.to_vec()))
            .unwrap();
    }
    match association.receive().unwrap() {
        Pdu::PData { data } => command::parse_response(&data[0].data).unwrap().status,
        other => panic!("no C-STORE response but {other:?}"),
    }
}
