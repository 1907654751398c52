//! DICOMweb with independently written peers: the Python dicomweb-client
//! stores, searches (three levels, match keys), retrieves and reads
//! metadata; Orthanc pushes a study by STOW-RS with its own client (and
//! pulls it back by QIDO-RS + WADO-RS).

use std::collections::BTreeMap;
use std::process::Command;

use reqwest::Method;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use ctaflow::service::storage::Archive;
use ctaflow::service::storage::Store;

use crate::support::app::{App, temp_dir};
use crate::support::fixtures::two_studies;
use crate::support::orthanc::Orthanc;
use crate::support::peers::{peer, python};

const CLIENT_SCRIPT: &str = r#"
import glob, json, sys
import pydicom
from dicomweb_client.api import DICOMwebClient

url, files_dir, token, study, series, instance = sys.argv[1:7]
client = DICOMwebClient(url=url, headers={"Authorization": "Bearer " + token})
files = sorted(glob.glob(files_dir + "/**/*.dcm", recursive=True))
originals = {}
datasets = []
for f in files:
    ds = pydicom.dcmread(f)
    originals[ds.SOPInstanceUID] = ds
    datasets.append(ds)
out = {}
stored = client.store_instances(datasets=datasets)
out["stored"] = sorted(i.ReferencedSOPInstanceUID for i in stored.ReferencedSOPSequence)
out["retrieve_url"] = stored.get("RetrieveURL")
uid = lambda items, tag: sorted(i[tag]["Value"][0] for i in items)
out["studies_pid_a"] = uid(client.search_for_studies(search_filters={"PatientID": "PID-A"}), "0020000D")
out["studies_name"] = uid(client.search_for_studies(search_filters={"PatientName": "Roe*"}), "0020000D")
out["studies_date"] = uid(client.search_for_studies(search_filters={"StudyDate": "20240101-20241231"}), "0020000D")
out["series_ct"] = uid(client.search_for_series(study, search_filters={"Modality": "CT"}), "0020000E")
out["series_all_mr"] = uid(client.search_for_series(search_filters={"Modality": "MR"}), "0020000E")
out["instances_n2"] = uid(client.search_for_instances(study, series, search_filters={"InstanceNumber": "2"}), "00080018")
out["instances_any"] = len(client.search_for_instances(search_filters={"PatientID": "PID-A"}))
retrieved = client.retrieve_study(study)
out["retrieved"] = sorted(d.SOPInstanceUID for d in retrieved)
out["pixels_equal"] = all(d.PixelData == originals[d.SOPInstanceUID].PixelData for d in retrieved)
one = client.retrieve_instance(study, series, instance)
out["instance_pixels_equal"] = one.PixelData == originals[instance].PixelData
meta = client.retrieve_study_metadata(study)
out["metadata_count"] = len(meta)
out["metadata_names"] = sorted(set(m["00100010"]["Value"][0]["Alphabetic"] for m in meta))
out["metadata_has_pixels"] = any("7FE00010" in m for m in meta)
sm = client.retrieve_series_metadata(study, series)
out["series_metadata_rows"] = sorted(set(pydicom.Dataset.from_json(m).Rows for m in sm))
print(json.dumps(out))
"#;

#[tokio::test]
async fn dicomweb_client_stores_searches_retrieves_and_reads_metadata() {
    let Some(python) = python() else { return };
    let app = App::start(&["--workers", "0", "--api-tokens", "dwc-token"]);
    let (a, pa, b, pb) = two_studies("dwc");
    let dir = temp_dir("dwc-files");
    for (i, p) in pa.iter().chain(&pb).enumerate() {
        std::fs::copy(p, dir.join(format!("{i:03}.dcm"))).unwrap();
    }
    let script = dir.join("client.py");
    std::fs::write(&script, CLIENT_SCRIPT).unwrap();
    let out = Command::new(&python)
        .arg(&script)
        .arg(format!("{}/dicomweb", app.base))
        .arg(&dir)
        .args([
            "dwc-token",
            &a.study_uid(),
            &a.series_uid(1),
            &a.instance_uid(1, 0),
        ])
        .output()
        .expect("python");
    assert!(
        out.status.success(),
        "dicomweb-client failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("the script's JSON");
    let sorted = |mut v: Vec<String>| {
        v.sort();
        v
    };
    let all: Vec<String> = (0..3)
        .flat_map(|p| (0..2).map(move |s| (p, s)))
        .map(|(p, s)| a.instance_uid(p, s))
        .chain((0..2).map(|s| b.instance_uid(0, s)))
        .collect();
    assert_eq!(v["stored"], json!(sorted(all)));
    // Two studies in one request: no single study Retrieve URL.
    assert_eq!(v["retrieve_url"], Value::Null);
    assert_eq!(v["studies_pid_a"], json!([a.study_uid()]));
    assert_eq!(v["studies_name"], json!([b.study_uid()]));
    assert_eq!(v["studies_date"], json!([a.study_uid()]));
    assert_eq!(
        v["series_ct"],
        json!(sorted((0..3).map(|p| a.series_uid(p)).collect()))
    );
    assert_eq!(v["series_all_mr"], json!([b.series_uid(0)]));
    assert_eq!(v["instances_n2"], json!([a.instance_uid(1, 1)]));
    assert_eq!(v["instances_any"], 6);
    let study_instances: Vec<String> = (0..3)
        .flat_map(|p| (0..2).map(move |s| (p, s)))
        .map(|(p, s)| a.instance_uid(p, s))
        .collect();
    assert_eq!(v["retrieved"], json!(sorted(study_instances)));
    assert_eq!(v["pixels_equal"], true);
    assert_eq!(v["instance_pixels_equal"], true);
    assert_eq!(v["metadata_count"], 6);
    assert_eq!(v["metadata_names"], json!(["Doe^Jane"]));
    assert_eq!(v["metadata_has_pixels"], false);
    assert_eq!(v["series_metadata_rows"], json!([8]));
}

fn sha(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

#[tokio::test]
async fn orthanc_pushes_a_study_by_stow_rs_and_pulls_it_back_by_qido_and_wado() {
    if peer("Orthanc").is_none() {
        return;
    }
    let data = temp_dir("orthanc-push");
    let mut app = App::start_in(&data, &["--workers", "0", "--api-tokens", "orthanc-token"]);
    let servers = json!({
        "ctaflow": {
            "Url": format!("{}/dicomweb/", app.base),
            "HttpHeaders": { "Authorization": "Bearer orthanc-token" },
        }
    });
    let orthanc = Orthanc::start(json!({
        "DicomServerEnabled": false,
        "ConcurrentJobs": 1,
        "DicomWeb": { "Servers": servers },
    }))
    .await;
    let (a, pa, _, _) = two_studies("orthanc");
    let mut originals = BTreeMap::new();
    let mut study_id = String::new();
    for p in &pa {
        let bytes = std::fs::read(p).unwrap();
        originals.insert(sha(&bytes), p.clone());
        let r = orthanc.call(Method::POST, "/instances", Some(bytes)).await;
        assert_eq!(r["Status"], "Success", "{r}");
        study_id = r["ParentStudy"].as_str().unwrap().to_owned();
    }
    // Orthanc's own STOW-RS client sends the whole study in one request.
    let body = serde_json::to_vec(&json!({ "Resources": [study_id] })).unwrap();
    orthanc
        .call(Method::POST, "/dicom-web/servers/ctaflow/stow", Some(body))
        .await;
    let s = app
        .get("/v1/studies/{study_uid}", &[&a.study_uid()])
        .await
        .json();
    assert_eq!(s["instances"], 6, "{s}");

    // Orthanc finds the study by QIDO-RS and retrieves it by WADO-RS.
    orthanc
        .call(Method::DELETE, &format!("/studies/{study_id}"), None)
        .await;
    let query = serde_json::to_vec(&json!({
        "Uri": "/studies",
        "Arguments": { "PatientID": "PID-A" },
    }))
    .unwrap();
    let found = orthanc
        .call(Method::POST, "/dicom-web/servers/ctaflow/get", Some(query))
        .await;
    assert_eq!(found[0]["0020000D"]["Value"][0], a.study_uid(), "{found}");
    let pull = serde_json::to_vec(&json!({
        "Resources": [{ "Study": a.study_uid() }],
    }))
    .unwrap();
    orthanc
        .call(
            Method::POST,
            "/dicom-web/servers/ctaflow/retrieve",
            Some(pull),
        )
        .await;
    let back = orthanc.call(Method::GET, "/instances", None).await;
    assert_eq!(back.as_array().map(Vec::len), Some(6), "{back}");
    for id in back.as_array().unwrap() {
        let path = format!("/instances/{}/file", id.as_str().unwrap());
        let res = orthanc
            .client
            .get(format!("{}{path}", orthanc.base))
            .send()
            .await
            .unwrap();
        let bytes = res.bytes().await.unwrap();
        assert!(
            originals.contains_key(&sha(&bytes)),
            "an instance came back from ctaflow with other bytes"
        );
    }
    drop(orthanc);

    // ctaflow stored every instance byte for byte.
    app.terminate();
    let store = Store::open(&data).await.unwrap();
    let archive = Archive::open(&store, &data).unwrap();
    let stored = archive.study_instances(&a.study_uid()).await.unwrap();
    assert_eq!(stored.len(), 6);
    for (_, path) in &stored {
        let bytes = std::fs::read(path).unwrap();
        assert!(
            originals.contains_key(&sha(&bytes)),
            "ctaflow stored an instance with other bytes than Orthanc was given"
        );
    }
    store.close().await;
}
