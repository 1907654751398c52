//! QIDO-RS (PS3.18 section 10.6): search for studies, series and instances.
//! Match keys (keyword or tag) are matched in SQL on the index's columns,
//! with `*`/`?` wildcards, UID lists and date/time ranges (PS3.4 C.2.2.2);
//! results carry the required return attributes of their level (PS3.18
//! tables 10.6.3-3 to -5) from the stored headers, plus `includefield`.
//! A parameter it does not support is refused, naming it: a query is never
//! widened by ignoring a key.

use axum::extract::{Path, RawQuery, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodRouter, get};
use dicom_core::Tag;
use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
use dicom_dictionary_std::{StandardDataDictionary, tags};
use serde_json::{Map, Value, json};
use sqlx::Arguments;
use sqlx::any::{Any, AnyArguments};

use crate::service::dicom_json::tag_key;
use crate::service::error::{ApiResult, Problem};
use crate::service::state::AppState;
use crate::service::storage::store::Backend;

use crate::service::dicomweb::{
    attr, base_url, dicom_json, instance_url, require_dicom_json, series_url, study_url,
};

pub const MAX_LIMIT: i64 = 1000;
pub const DEFAULT_LIMIT: i64 = 100;
pub const MAX_OFFSET: i64 = i32::MAX as i64;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Study,
    Series,
    Instance,
}

impl Level {
    fn name(self) -> &'static str {
        match self {
            Level::Study => "study",
            Level::Series => "series",
            Level::Instance => "instance",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// UID list matching; no wildcards.
    Uid,
    /// Single value or wildcard matching, case-sensitive.
    Text,
    /// A value list of code strings (Modality): any of them.
    Codes,
    /// Person name: as Text, or fuzzy (case-insensitive, any component).
    Name,
    Date,
    Time,
    Int,
    /// ModalitiesInStudy: studies with a series of any of the modalities.
    Modalities,
}

/// A supported match key: its attribute, level and index column.
struct Key {
    tag: Tag,
    keyword: &'static str,
    vr: &'static str,
    level: Level,
    kind: Kind,
    column: &'static str,
}

const fn key(
    tag: Tag,
    keyword: &'static str,
    vr: &'static str,
    level: Level,
    kind: Kind,
    column: &'static str,
) -> Key {
    Key {
        tag,
        keyword,
        vr,
        level,
        kind,
        column,
    }
}

use Kind::*;
use Level::{Instance, Series, Study};

const KEYS: &[Key] = &[
    key(
        tags::STUDY_INSTANCE_UID,
        "StudyInstanceUID",
        "UI",
        Study,
        Uid,
        "study_uid",
    ),
    key(
        tags::PATIENT_ID,
        "PatientID",
        "LO",
        Study,
        Text,
        "patient_id",
    ),
    key(
        tags::PATIENT_NAME,
        "PatientName",
        "PN",
        Study,
        Name,
        "patient_name",
    ),
    key(
        tags::PATIENT_BIRTH_DATE,
        "PatientBirthDate",
        "DA",
        Study,
        Date,
        "patient_birth_date",
    ),
    key(
        tags::PATIENT_SEX,
        "PatientSex",
        "CS",
        Study,
        Codes,
        "patient_sex",
    ),
    key(
        tags::ACCESSION_NUMBER,
        "AccessionNumber",
        "SH",
        Study,
        Text,
        "accession_number",
    ),
    key(
        tags::STUDY_DATE,
        "StudyDate",
        "DA",
        Study,
        Date,
        "study_date",
    ),
    key(
        tags::STUDY_TIME,
        "StudyTime",
        "TM",
        Study,
        Time,
        "study_time",
    ),
    key(tags::STUDY_ID, "StudyID", "SH", Study, Text, "study_id"),
    key(
        tags::STUDY_DESCRIPTION,
        "StudyDescription",
        "LO",
        Study,
        Text,
        "study_description",
    ),
    key(
        tags::REFERRING_PHYSICIAN_NAME,
        "ReferringPhysicianName",
        "PN",
        Study,
        Name,
        "referring_physician_name",
    ),
    key(
        tags::MODALITIES_IN_STUDY,
        "ModalitiesInStudy",
        "CS",
        Study,
        Modalities,
        "modality",
    ),
    key(
        tags::SERIES_INSTANCE_UID,
        "SeriesInstanceUID",
        "UI",
        Series,
        Uid,
        "series_uid",
    ),
    key(tags::MODALITY, "Modality", "CS", Series, Codes, "modality"),
    key(
        tags::SERIES_NUMBER,
        "SeriesNumber",
        "IS",
        Series,
        Int,
        "series_number",
    ),
    key(
        tags::SERIES_DESCRIPTION,
        "SeriesDescription",
        "LO",
        Series,
        Text,
        "series_description",
    ),
    key(
        tags::SOP_INSTANCE_UID,
        "SOPInstanceUID",
        "UI",
        Instance,
        Uid,
        "sop_instance_uid",
    ),
    key(
        tags::SOP_CLASS_UID,
        "SOPClassUID",
        "UI",
        Instance,
        Uid,
        "sop_class_uid",
    ),
    key(
        tags::INSTANCE_NUMBER,
        "InstanceNumber",
        "IS",
        Instance,
        Int,
        "instance_number",
    ),
];

/// Attributes every result of a level carries, present even when empty
/// (PS3.18 tables 10.6.3-3, -4, -5); the computed ones are added apart.
const STUDY_RETURN: &[(Tag, &str)] = &[
    (tags::STUDY_DATE, "DA"),
    (tags::STUDY_TIME, "TM"),
    (tags::ACCESSION_NUMBER, "SH"),
    (tags::REFERRING_PHYSICIAN_NAME, "PN"),
    (tags::PATIENT_NAME, "PN"),
    (tags::PATIENT_ID, "LO"),
    (tags::PATIENT_BIRTH_DATE, "DA"),
    (tags::PATIENT_SEX, "CS"),
    (tags::STUDY_INSTANCE_UID, "UI"),
    (tags::STUDY_ID, "SH"),
];
const SERIES_RETURN: &[(Tag, &str)] = &[
    (tags::MODALITY, "CS"),
    (tags::SERIES_DESCRIPTION, "LO"),
    (tags::SERIES_INSTANCE_UID, "UI"),
    (tags::SERIES_NUMBER, "IS"),
    (tags::PERFORMED_PROCEDURE_STEP_START_DATE, "DA"),
    (tags::PERFORMED_PROCEDURE_STEP_START_TIME, "TM"),
];
const INSTANCE_RETURN: &[(Tag, &str)] = &[
    (tags::SOP_CLASS_UID, "UI"),
    (tags::SOP_INSTANCE_UID, "UI"),
    (tags::INSTANCE_NUMBER, "IS"),
    (tags::ROWS, "US"),
    (tags::COLUMNS, "US"),
    (tags::BITS_ALLOCATED, "US"),
    (tags::NUMBER_OF_FRAMES, "IS"),
];
/// Returned when the stored header has them.
const IF_PRESENT: &[Tag] = &[
    tags::TIMEZONE_OFFSET_FROM_UTC,
    tags::REQUEST_ATTRIBUTES_SEQUENCE,
    tags::STUDY_DESCRIPTION,
];

/// A parsed QIDO-RS query.
#[derive(Debug, Default)]
pub struct Query {
    matches: Vec<(usize, String)>,
    include: Vec<Tag>,
    include_all: bool,
    fuzzy: bool,
    limit: i64,
    offset: i64,
    /// True when `limit` was not given (the server's default applies).
    default_limit: bool,
    /// What was ignored, for the response's Warning headers.
    ignored: Vec<String>,
}

fn bad(detail: impl Into<String>, field: &str) -> Problem {
    Problem::bad_request(detail).with_field(field.to_owned())
}

/// A tag from a keyword, `ggggeeee` or `(gggg,eeee)`.
fn parse_attribute(s: &str) -> Option<Tag> {
    let hex = s.trim_matches(|c| c == '(' || c == ')').replace(',', "");
    if hex.len() == 8 && hex.chars().all(|c| c.is_ascii_hexdigit()) {
        let n = u32::from_str_radix(&hex, 16).ok()?;
        return Some(Tag((n >> 16) as u16, (n & 0xFFFF) as u16));
    }
    StandardDataDictionary.by_name(s).map(|e| e.tag())
}

fn keyword_of(tag: Tag) -> String {
    StandardDataDictionary
        .by_tag(tag)
        .map_or_else(|| tag_key(tag), |e| e.alias().to_owned())
}

/// The keywords a search at `level` matches on, in the order of [`KEYS`]
/// (openapi.yaml lists the same).
pub fn match_keywords(level: Level) -> Vec<&'static str> {
    KEYS.iter()
        .filter(|k| k.level <= level)
        .map(|k| k.keyword)
        .collect()
}

fn supported(level: Level) -> String {
    KEYS.iter()
        .filter(|k| k.level <= level)
        .map(|k| k.keyword)
        .collect::<Vec<_>>()
        .join(", ")
}

impl Query {
    pub fn parse(raw: Option<&str>, level: Level) -> ApiResult<Self> {
        let pairs: Vec<(String, String)> = serde_urlencoded::from_str(raw.unwrap_or(""))
            .map_err(|e| bad(format!("the query string cannot be decoded: {e}"), "query"))?;
        let mut q = Query {
            limit: DEFAULT_LIMIT,
            default_limit: true,
            ..Query::default()
        };
        for (name, value) in pairs {
            match name.as_str() {
                "limit" => {
                    q.limit = value
                        .parse()
                        .ok()
                        .filter(|l| (1..=MAX_LIMIT).contains(l))
                        .ok_or_else(|| {
                            bad(
                                format!(
                                    "limit must be an integer from 1 to {MAX_LIMIT}, not '{value}'"
                                ),
                                "limit",
                            )
                        })?;
                    q.default_limit = false;
                }
                "offset" => {
                    q.offset = value
                        .parse()
                        .ok()
                        .filter(|o| (0..=MAX_OFFSET).contains(o))
                        .ok_or_else(|| {
                            bad(
                                format!(
                                    "offset must be an integer from 0 to {MAX_OFFSET}, not '{value}'"
                                ),
                                "offset",
                            )
                        })?;
                }
                "fuzzymatching" => {
                    q.fuzzy = match value.as_str() {
                        "true" => true,
                        "false" => false,
                        _ => {
                            return Err(bad(
                                format!("fuzzymatching must be true or false, not '{value}'"),
                                "fuzzymatching",
                            ));
                        }
                    }
                }
                "includefield" => q.push_include(&value),
                other => q.push_match(other, value, level)?,
            }
        }
        Ok(q)
    }

    /// `includefield` names: an attribute the server cannot return (not a
    /// keyword or tag, or inside a sequence) is ignored and named in a
    /// Warning header, as PS3.18 8.3.4 lets an origin server do.
    fn push_include(&mut self, value: &str) {
        for f in value.split(',').map(str::trim).filter(|f| !f.is_empty()) {
            if f == "all" {
                self.include_all = true;
            } else if f.contains('.') {
                self.ignored.push(format!(
                    "includefield '{f}': attributes inside sequences are not returned"
                ));
            } else if let Some(tag) = parse_attribute(f) {
                self.include.push(tag);
            } else {
                self.ignored.push(format!(
                    "includefield '{f}' is not a DICOM attribute keyword or tag; ignored"
                ));
            }
        }
    }

    /// Warnings about parameters that were ignored.
    pub fn ignored(&self) -> &[String] {
        &self.ignored
    }

    fn push_match(&mut self, name: &str, value: String, level: Level) -> ApiResult<()> {
        if name.contains('.') {
            return Err(bad(
                format!("match key '{name}': matching inside sequences is not supported"),
                name,
            ));
        }
        let Some(tag) = parse_attribute(name) else {
            return Err(bad(
                format!(
                    "'{name}' is neither a QIDO-RS parameter (limit, offset, includefield, fuzzymatching) nor a DICOM attribute keyword or tag"
                ),
                name,
            ));
        };
        let Some(i) = KEYS.iter().position(|k| k.tag == tag) else {
            return Err(bad(
                format!(
                    "{} ({}) is not supported as a match key at the {} level; supported: {}",
                    keyword_of(tag),
                    tag_key(tag),
                    level.name(),
                    supported(level)
                ),
                name,
            ));
        };
        let k = &KEYS[i];
        if k.level > level {
            let hint = if k.kind == Codes && k.column == "modality" {
                "; at the study level use ModalitiesInStudy"
            } else {
                ""
            };
            return Err(bad(
                format!(
                    "{} is a {}-level match key and cannot be used in a {}-level search{hint}",
                    k.keyword,
                    k.level.name(),
                    level.name()
                ),
                name,
            ));
        }
        if self.matches.iter().any(|(j, _)| *j == i) {
            return Err(bad(format!("match key {} is given twice", k.keyword), name));
        }
        check_value(k, &value)?;
        self.matches.push((i, value));
        Ok(())
    }
}

fn is_date(s: &str) -> bool {
    s.len() == 8 && s.bytes().all(|b| b.is_ascii_digit())
}

/// `HH`, `HHMM`, `HHMMSS` or `HHMMSS.F` to `HHMMSS.FFFFFF`.
fn is_time(s: &str) -> bool {
    let digits = |t: &str| t.bytes().all(|b| b.is_ascii_digit());
    match s.split_once('.') {
        None => matches!(s.len(), 2 | 4 | 6) && digits(s),
        Some((hms, frac)) => {
            hms.len() == 6 && digits(hms) && (1..=6).contains(&frac.len()) && digits(frac)
        }
    }
}

/// A UID: digits and dots, 1 to 64 of them.
fn is_uid(s: &str) -> bool {
    (1..=64).contains(&s.len()) && s.bytes().all(|b| b.is_ascii_digit() || b == b'.')
}

/// An Integer String as a match value: an optional sign and 1 to 11 digits.
fn is_integer(s: &str) -> bool {
    let d = s.strip_prefix(['+', '-']).unwrap_or(s);
    (1..=11).contains(&d.len()) && d.bytes().all(|b| b.is_ascii_digit())
}

fn check_value(k: &Key, v: &str) -> ApiResult<()> {
    if v.is_empty() {
        return Ok(());
    }
    let ok = match k.kind {
        Uid => v.split([',', '\\']).all(is_uid),
        Int => is_integer(v),
        Date | Time => {
            let check = if k.kind == Date { is_date } else { is_time };
            match v.split_once('-') {
                Some((a, b)) => {
                    (a.is_empty() || check(a))
                        && (b.is_empty() || check(b))
                        && !(a.is_empty() && b.is_empty())
                }
                None => check(v),
            }
        }
        Codes | Modalities => v.split([',', '\\']).all(|c| !c.is_empty()),
        Text | Name => v.chars().count() <= 256,
    };
    if ok {
        return Ok(());
    }
    let expected = match k.kind {
        Uid => {
            "a UID (digits and dots, at most 64) or a comma-separated list of UIDs (no wildcards)"
        }
        Int => "an integer of at most 11 digits",
        Date => "a date YYYYMMDD or a range YYYYMMDD-YYYYMMDD, -YYYYMMDD, YYYYMMDD-",
        Time => "a time HHMMSS[.FFFFFF] (or HH, HHMM) or a range of them",
        Codes | Modalities => "a code or a comma-separated list of codes",
        Text | Name => "at most 256 characters",
    };
    Err(bad(
        format!("{} must be {expected}, not '{v}'", k.keyword),
        k.keyword,
    ))
}

/// `*` and `?` as SQLite GLOB patterns (case-sensitive), other GLOB
/// specials taken literally.
fn glob(v: &str) -> String {
    v.replace('[', "[[]")
}

/// `*` and `?` as a LIKE pattern (case-insensitive) with `\` as escape.
fn like(v: &str) -> String {
    let mut out = String::new();
    for c in v.chars() {
        match c {
            '%' | '_' | '\\' => {
                out.push('\\');
                out.push(c);
            }
            '*' => out.push('%'),
            '?' => out.push('_'),
            c => out.push(c),
        }
    }
    out
}

/// A statement with numbered placeholders (`$1`, …: both backends read
/// them) and the values bound to them.
struct Sql {
    text: String,
    args: AnyArguments,
    backend: Backend,
    /// A value that could not be encoded (none of the types used can fail).
    error: Option<String>,
}

impl Sql {
    fn new(backend: Backend) -> Self {
        Self {
            text: String::new(),
            args: AnyArguments::default(),
            backend,
            error: None,
        }
    }

    fn push(&mut self, sql: impl AsRef<str>) {
        self.text.push_str(sql.as_ref());
    }

    fn bind<T>(&mut self, value: T)
    where
        T: for<'t> sqlx::Encode<'t, Any> + sqlx::Type<Any>,
    {
        if let Err(e) = self.args.add(value) {
            self.error.get_or_insert(e.to_string());
        }
        self.text.push_str(&format!("${}", self.args.len()));
    }
}

fn push_list(qb: &mut Sql, values: &str) {
    for (i, v) in values.split([',', '\\']).enumerate() {
        if i > 0 {
            qb.push(", ");
        }
        qb.bind(v.to_owned());
    }
    qb.push(")");
}

/// One match key as a condition on the instances table aliased `i`.
fn push_condition(qb: &mut Sql, k: &Key, v: &str, fuzzy: bool) {
    if v.is_empty() {
        return; // universal matching: the attribute is returned, nothing is filtered
    }
    let col = format!("i.{}", k.column);
    qb.push(" AND ");
    match k.kind {
        Uid | Codes => {
            qb.push(format!("{col} IN ("));
            push_list(qb, v);
        }
        Modalities => {
            qb.push("i.study_uid IN (SELECT m.study_uid FROM instances m WHERE m.modality IN (");
            push_list(qb, v);
            qb.push(")");
        }
        Int => {
            qb.push(format!("{col} = "));
            qb.bind(v.parse::<i64>().unwrap_or_default());
        }
        Date | Time => {
            let (a, b) = v.split_once('-').unwrap_or((v, v));
            qb.push("(1 = 1");
            if !a.is_empty() {
                qb.push(format!(" AND {col} >= "));
                qb.bind(a.to_owned());
            }
            if !b.is_empty() {
                // A time range's end holds every time that starts with it.
                qb.push(format!(" AND substr({col}, 1, {}) <= ", b.len()));
                qb.bind(b.to_owned());
            }
            qb.push(")");
        }
        Name if fuzzy => {
            // Case-insensitive, and at the start of any name component.
            let p = format!("{}%", like(v).trim_end_matches('%'));
            let ilike = qb.backend.ilike();
            qb.push(format!("({col} {ilike} "));
            qb.bind(p.clone());
            qb.push(format!(" ESCAPE '\\' OR {col} {ilike} "));
            qb.bind(format!("%^{p}"));
            qb.push(" ESCAPE '\\')");
        }
        Text | Name => {
            // Wildcards match case-sensitively: GLOB in SQLite (whose LIKE
            // ignores case), LIKE in PostgreSQL.
            if v.contains(['*', '?']) && qb.backend == Backend::Sqlite {
                qb.push(format!("{col} GLOB "));
                qb.bind(glob(v));
            } else if v.contains(['*', '?']) {
                qb.push(format!("{col} LIKE "));
                qb.bind(like(v));
                qb.push(" ESCAPE '\\'");
            } else {
                qb.push(format!("{col} = "));
                qb.bind(v.to_owned());
            }
        }
    }
}

#[derive(Debug, sqlx::FromRow)]
struct Hit {
    study_uid: String,
    series_uid: Option<String>,
    sop_instance_uid: Option<String>,
    instances: i64,
    series: i64,
    modalities: Option<String>,
    header: Option<String>,
}

/// Where a search is scoped by its URL (the path's UIDs).
#[derive(Debug, Default, serde::Deserialize)]
pub struct Scope {
    #[serde(rename = "study_uid")]
    study: Option<String>,
    #[serde(rename = "series_uid")]
    series: Option<String>,
}

async fn run(state: &AppState, level: Level, scope: &Scope, q: &Query) -> ApiResult<Vec<Hit>> {
    let mut qb = Sql::new(state.archive.backend());
    let modalities = qb.backend.concat_distinct("s.modality");
    match level {
        Study => qb.push(format!(
            "SELECT s.study_uid, NULL AS series_uid, NULL AS sop_instance_uid, COUNT(*) AS instances, \
             COUNT(DISTINCT s.series_uid) AS series, {modalities} AS modalities, \
             (SELECT h.header FROM instances h WHERE h.study_uid = s.study_uid AND h.header IS NOT NULL LIMIT 1) AS header \
             FROM instances s WHERE s.study_uid IN (SELECT i.study_uid FROM instances i WHERE 1 = 1",
        )),
        Series => qb.push(format!(
            "SELECT MIN(s.study_uid) AS study_uid, s.series_uid, NULL AS sop_instance_uid, COUNT(*) AS instances, \
             1 AS series, {modalities} AS modalities, \
             (SELECT h.header FROM instances h WHERE h.series_uid = s.series_uid AND h.header IS NOT NULL LIMIT 1) AS header \
             FROM instances s WHERE s.series_uid IN (SELECT i.series_uid FROM instances i WHERE 1 = 1",
        )),
        Instance => qb.push(
            "SELECT i.study_uid, i.series_uid, i.sop_instance_uid, 1 AS instances, 1 AS series, \
             i.modality AS modalities, i.header FROM instances i WHERE 1 = 1",
        ),
    };
    if let Some(s) = &scope.study {
        qb.push(" AND i.study_uid = ");
        qb.bind(s.clone());
    }
    if let Some(s) = &scope.series {
        qb.push(" AND i.series_uid = ");
        qb.bind(s.clone());
    }
    for (i, v) in &q.matches {
        push_condition(&mut qb, &KEYS[*i], v, q.fuzzy);
    }
    match level {
        Study => qb.push(
            ") GROUP BY s.study_uid \
             ORDER BY MAX(s.study_date) DESC NULLS LAST, MAX(s.study_time) DESC NULLS LAST, s.study_uid",
        ),
        Series => qb.push(
            ") GROUP BY s.series_uid \
             ORDER BY MIN(s.study_uid), MIN(s.series_number) NULLS FIRST, s.series_uid",
        ),
        Instance => qb.push(
            " ORDER BY i.study_uid, i.series_uid, i.instance_number NULLS FIRST, i.sop_instance_uid",
        ),
    };
    // One more than asked tells whether there are more.
    qb.push(" LIMIT ");
    qb.bind(q.limit + 1);
    qb.push(" OFFSET ");
    qb.bind(q.offset);
    if let Some(e) = qb.error {
        tracing::error!(error = %e, "cannot bind a query value");
        return Err(Problem::internal());
    }
    let rows = sqlx::query_as_with::<Any, Hit, _>(sqlx::AssertSqlSafe(qb.text), qb.args)
        .fetch_all(state.archive.pool())
        .await
        .map_err(crate::service::storage::store::StoreError::from)?;
    Ok(rows)
}

fn put_from_header(
    out: &mut Map<String, Value>,
    header: &Map<String, Value>,
    tag: Tag,
    vr: Option<&str>,
) {
    let k = tag_key(tag);
    match header.get(&k) {
        Some(v) => {
            out.insert(k, v.clone());
        }
        None => {
            if let Some(vr) = vr {
                out.insert(k, json!({ "vr": vr }));
            }
        }
    }
}

/// One result: the level's return attributes (and those of the levels
/// above when the URL does not fix them), the match keys, includefield.
fn item(hit: &Hit, level: Level, scope: &Scope, q: &Query, base: &str) -> Value {
    let header: Map<String, Value> = hit
        .header
        .as_deref()
        .and_then(|h| serde_json::from_str(h).ok())
        .unwrap_or_default();
    let mut out = Map::new();
    let mut lists: Vec<&[(Tag, &str)]> = Vec::new();
    if level == Study || scope.study.is_none() {
        lists.push(STUDY_RETURN);
    }
    if level == Series || (level == Instance && scope.series.is_none()) {
        lists.push(SERIES_RETURN);
    }
    if level == Instance {
        lists.push(INSTANCE_RETURN);
    }
    for (tag, vr) in lists.into_iter().flatten() {
        put_from_header(&mut out, &header, *tag, Some(*vr));
    }
    for tag in IF_PRESENT {
        put_from_header(&mut out, &header, *tag, None);
    }
    for (i, _) in &q.matches {
        let k = &KEYS[*i];
        if k.kind != Modalities {
            put_from_header(&mut out, &header, k.tag, Some(k.vr));
        }
    }
    for tag in &q.include {
        put_from_header(&mut out, &header, *tag, None);
    }
    if q.include_all {
        if level == Instance {
            for (k, v) in &header {
                out.entry(k.clone()).or_insert_with(|| v.clone());
            }
        } else {
            for k in KEYS
                .iter()
                .filter(|k| k.level <= level && k.kind != Modalities)
            {
                put_from_header(&mut out, &header, k.tag, None);
            }
        }
    }
    // What the index knows, whatever the header says.
    out.insert("0020000D".into(), attr("UI", json!(hit.study_uid)));
    out.insert("00080056".into(), attr("CS", json!("ONLINE")));
    let url = match (level, &hit.series_uid, &hit.sop_instance_uid) {
        (Instance, Some(se), Some(i)) => {
            out.insert("0020000E".into(), attr("UI", json!(se)));
            out.insert("00080018".into(), attr("UI", json!(i)));
            instance_url(base, &hit.study_uid, se, i)
        }
        (Series, Some(se), _) => {
            out.insert("0020000E".into(), attr("UI", json!(se)));
            out.insert("00201209".into(), attr("IS", json!(hit.instances)));
            series_url(base, &hit.study_uid, se)
        }
        _ => {
            let mods: Vec<Value> = hit
                .modalities
                .as_deref()
                .unwrap_or("")
                .split(',')
                .filter(|m| !m.is_empty())
                .map(|m| json!(m))
                .collect();
            let mut m = json!({ "vr": "CS" });
            if !mods.is_empty() {
                m["Value"] = Value::Array(mods);
            }
            out.insert("00080061".into(), m);
            out.insert("00201206".into(), attr("IS", json!(hit.series)));
            out.insert("00201208".into(), attr("IS", json!(hit.instances)));
            study_url(base, &hit.study_uid)
        }
    };
    out.insert("00081190".into(), attr("UR", json!(url)));
    // DICOM JSON objects are keyed in tag order.
    let mut sorted: Vec<(String, Value)> = out.into_iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    Value::Object(sorted.into_iter().collect())
}

async fn search(
    state: &AppState,
    level: Level,
    scope: Scope,
    raw: Option<String>,
    headers: &HeaderMap,
) -> ApiResult<Response> {
    require_dicom_json(headers)?;
    for (uid, field) in [(&scope.study, "study_uid"), (&scope.series, "series_uid")] {
        if let Some(uid) = uid
            && !is_uid(uid)
        {
            return Err(bad(
                format!("{field} must be a UID (digits and dots, at most 64)"),
                field,
            ));
        }
    }
    let q = Query::parse(raw.as_deref(), level)?;
    let mut hits = run(state, level, &scope, &q).await?;
    let more = hits.len() as i64 > q.limit;
    hits.truncate(q.limit as usize);
    if hits.is_empty() {
        let mut res = StatusCode::NO_CONTENT.into_response();
        warn_ignored(&mut res, &q);
        return Ok(res);
    }
    let base = base_url(state, headers);
    let items: Vec<Value> = hits
        .iter()
        .map(|h| item(h, level, &scope, &q, &base))
        .collect();
    let mut res = dicom_json(StatusCode::OK, &Value::Array(items));
    if more {
        // PS3.18 8.3.4.4: say that the results were cut.
        let next = q.offset + q.limit;
        let text = if q.default_limit {
            format!(
                "299 ctaflow \"The number of results exceeded the default limit of {}; request more with offset={next}\"",
                q.limit
            )
        } else {
            format!("299 ctaflow \"More results are available; request them with offset={next}\"")
        };
        if let Ok(v) = HeaderValue::from_str(&text) {
            res.headers_mut().append("warning", v);
        }
    }
    warn_ignored(&mut res, &q);
    Ok(res)
}

/// One `Warning: 299` header per ignored parameter, its text made ASCII.
fn warn_ignored(res: &mut Response, q: &Query) {
    for w in q.ignored() {
        let text: String = w
            .chars()
            .flat_map(char::escape_default)
            .filter(|c| *c != '"')
            .take(512)
            .collect();
        if let Ok(v) = HeaderValue::from_str(&format!("299 ctaflow \"{text}\"")) {
            res.headers_mut().append("warning", v);
        }
    }
}

/// `GET` of a QIDO-RS search at `level`, within the study (and series)
/// its path names, if any.
pub fn search_at(level: Level) -> MethodRouter<AppState> {
    get(
        move |State(state): State<AppState>,
              Path(scope): Path<Scope>,
              RawQuery(raw): RawQuery,
              headers: HeaderMap| async move {
            search(&state, level, scope, raw, &headers).await
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_are_checked_and_named() {
        let q = Query::parse(
            Some("PatientID=ABC&00080020=20200101-&includefield=00081030,PatientAge&limit=5&offset=2"),
            Study,
        )
        .unwrap();
        assert_eq!(q.matches.len(), 2);
        assert_eq!(q.include, vec![tags::STUDY_DESCRIPTION, tags::PATIENT_AGE]);
        assert_eq!((q.limit, q.offset, q.default_limit), (5, 2, false));
        for (query, needle) in [
            ("limit=0", "1 to 1000"),
            ("limit=5000", "1 to 1000"),
            ("offset=-1", "offset"),
            ("Modality=CT", "ModalitiesInStudy"),
            (
                "PatientWeight=70",
                "PatientWeight (00101030) is not supported",
            ),
            ("NoSuchKey=1", "neither a QIDO-RS parameter"),
            ("StudyDate=2020-01-01", "YYYYMMDD"),
            ("StudyInstanceUID=1.2.*", "no wildcards"),
            ("fuzzymatching=yes", "true or false"),
            ("PatientID=a&PatientID=b", "given twice"),
        ] {
            let e = Query::parse(Some(query), Study).unwrap_err();
            assert_eq!(e.status, 400, "{query}");
            assert!(e.detail.contains(needle), "{query}: {}", e.detail);
        }
        assert!(Query::parse(Some("Modality=CT,MR&SeriesNumber=3"), Series).is_ok());
        assert!(Query::parse(Some("StudyTime=0800-1230.5"), Study).is_err());
        assert!(Query::parse(Some("StudyTime=0800-123000.5"), Study).is_ok());
        let q = Query::parse(Some("includefield=Nope,a.b,PatientAge"), Study).unwrap();
        assert_eq!(q.include, vec![tags::PATIENT_AGE]);
        assert_eq!(q.ignored().len(), 2, "{:?}", q.ignored());
        assert!(q.ignored()[0].contains("'Nope' is not a DICOM attribute"));
        for refused in [
            "StudyTime=12.",
            "StudyTime=1230.5",
            "StudyTime=123000.1234567",
            "SeriesNumber=123456789012",
            "SeriesNumber=1e3",
            "StudyInstanceUID=1.2.x",
            "StudyInstanceUID=1.2,,3",
        ] {
            assert!(Query::parse(Some(refused), Series).is_err(), "{refused}");
        }
        let long_name = format!("PatientName={}", "\u{e9}".repeat(256));
        assert!(Query::parse(Some(&long_name), Study).is_ok());
        let too_long = format!("PatientName={}", "e".repeat(257));
        assert!(Query::parse(Some(&too_long), Study).is_err());
        assert!(Query::parse(Some("SeriesNumber=-12345678901&StudyTime=-12"), Series).is_ok());
    }

    #[test]
    fn wildcards_translate_literally_otherwise() {
        assert_eq!(glob("Doe*[x]?"), "Doe*[[]x]?");
        assert_eq!(like("50%_a*b?"), "50\\%\\_a%b_");
    }
}
