//! PLY reader on top of `ply-rs-bw` (4.x, the maintained fork of the abandoned `ply-rs`,
//! which built in 17 s; the fork reads 1M vertices in ~220 ms). It covers everything the
//! design needs: ASCII, binary little- and big-endian, any integer list count/index type,
//! arbitrary elements (so `tristrips`), and per-element parsing with typed destination
//! structs, so vertices and faces go straight into small structs without hash maps.
//!
//! This module adds what the crate leaves to its callers:
//! * element counts checked against the bytes left before reading, so a header that
//!   claims 10^12 vertices in a 100-byte file is an error, not an allocation (the crate
//!   itself caps preallocation, but an element with no properties would loop);
//! * duplicate element / property names refused (the crate's header map would silently
//!   merge them and misread the payload);
//! * errors with element name and index, the line (ASCII) or byte offset (binary), and
//!   for ASCII a re-check of the failing line to name the token that is not a number;
//! * `face` lists named `vertex_indices` or `vertex_index`, fan-triangulated;
//! * `tristrips` lists decoded: -1 (or 0xFFFFFFFF in an unsigned list) restarts a strip,
//!   triangle k of a run is (s[k], s[k+1], s[k+2]) for even k and (s[k+1], s[k], s[k+2])
//!   for odd k, and strip triangles with a repeated index are skipped and counted;
//! * vertex x, y, z of any numeric type; every other element and property is ignored.

use std::collections::HashMap;
use std::io::ErrorKind;
use std::path::Path;

use ply_rs_bw::parser::{ParseError, Parser, Reader};
use ply_rs_bw::ply::{
    BeginList, ElementDef, Encoding, Header, PropertyAccess, PropertyAccessResult, PropertyType,
    ScalarType,
};

use crate::error::token_text;
use crate::{EndOf, FaceSink, LoadError, Location, MAX_VERTICES, MeshFormat, RawMesh};

/// Parses the bytes of a PLY file (any encoding); `path` is used in errors and the report.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<RawMesh, LoadError> {
    let mut reader = Reader::new(bytes);
    let header = Parser::<Ignored>::new()
        .read_header(&mut reader)
        .map_err(|e| header_error(path, &e))?;
    let payload_start = bytes.len() - reader.get_ref().len();
    let element_lines = check_header_names(bytes.get(..payload_start).unwrap_or_default(), path)?;
    let element_line = |name: &str| Location::Line(element_lines.get(name).copied().unwrap_or(1));

    let format = match header.encoding {
        Encoding::Ascii => MeshFormat::PlyAscii,
        Encoding::BinaryLittleEndian => MeshFormat::PlyBinaryLittleEndian,
        Encoding::BinaryBigEndian => MeshFormat::PlyBinaryBigEndian,
    };
    check_layout(&header, path, &element_line)?;
    check_counts(&header, bytes.len() - payload_start, path, &element_line)?;

    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut faces: Vec<(String, Vec<FaceElem>, usize)> = Vec::new();
    for (name, def) in &header.elements {
        let first_line = reader.line().max(1);
        let context = ElementContext {
            bytes,
            path,
            def,
            first_line,
            encoding: header.encoding,
        };
        match name.as_str() {
            "vertex" => {
                let vertices = Parser::<VertexElem>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(|e| context.error(&e, reader.get_ref().len()))?;
                positions = vertices.into_iter().map(|v| v.p).collect();
            }
            "face" | "tristrips" => {
                let lists = Parser::<FaceElem>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(|e| context.error(&e, reader.get_ref().len()))?;
                faces.push((name.clone(), lists, first_line));
            }
            _ => {
                Parser::<Ignored>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(|e| context.error(&e, reader.get_ref().len()))?;
                tracing::debug!(path = %path.display(), element = %name, "PLY element ignored");
            }
        }
    }

    let ascii = header.encoding == Encoding::Ascii;
    let vertex_first_line = payload_line_of(&header, "vertex", payload_start, bytes);
    if let Some(v) = positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(LoadError::NonFiniteCoordinate {
            path: path.to_owned(),
            at: Location::Element {
                name: "vertex".into(),
                index: v,
                line: vertex_first_line.map(|l| l + v),
                byte_offset: None,
            },
            vertex: v,
        });
    }
    if positions.len() > MAX_VERTICES {
        return Err(LoadError::Malformed {
            path: path.to_owned(),
            at: element_line("vertex"),
            message: "more vertices than 32-bit indices can address".into(),
        });
    }

    let vertex_count = positions.len();
    let estimate: usize = faces.iter().map(|(_, lists, _)| lists.len()).sum();
    let mut decoder = FaceDecoder {
        path,
        vertex_count,
        sink: FaceSink::with_capacity(estimate),
        strip_skipped: 0,
        polygon: Vec::with_capacity(8),
    };
    for (name, lists, first_line) in &faces {
        for (index, list) in lists.iter().enumerate() {
            let at = Location::Element {
                name: name.as_str().into(),
                index,
                line: ascii.then_some(first_line + index),
                byte_offset: None,
            };
            if name == "face" {
                decoder.face(list, at)?;
            } else {
                decoder.strip(list, at)?;
            }
        }
    }
    let FaceDecoder {
        sink,
        strip_skipped,
        ..
    } = decoder;
    if strip_skipped > 0 {
        tracing::debug!(path = %path.display(), strip_skipped, "degenerate strip triangles skipped");
    }
    Ok(RawMesh {
        source: path.to_owned(),
        format,
        positions,
        face_sizes: sink.face_sizes(),
        input_faces: sink.faces,
        triangles: sink.triangles,
        triangle_to_input: sink.triangle_to_input,
        strip_degenerate_triangles_skipped: strip_skipped,
    })
}

/// 1-based line of the first payload entry of `element` in an ASCII file, else `None`.
fn payload_line_of(
    header: &Header,
    element: &str,
    payload_start: usize,
    bytes: &[u8],
) -> Option<usize> {
    if header.encoding != Encoding::Ascii {
        return None;
    }
    let header_lines = bytes
        .get(..payload_start)?
        .iter()
        .filter(|&&b| b == b'\n')
        .count();
    let mut line = header_lines + 1;
    for (name, def) in &header.elements {
        if name == element {
            return Some(line);
        }
        line += def.count;
    }
    None
}

/// Refuses repeated element names, and repeated property names within an element, which
/// the header map would merge silently; returns each element's header line.
fn check_header_names(header: &[u8], path: &Path) -> Result<HashMap<String, usize>, LoadError> {
    let text = String::from_utf8_lossy(header);
    let mut elements: HashMap<String, usize> = HashMap::new();
    let mut properties: HashMap<String, usize> = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let number = i + 1;
        let mut words = line.split_ascii_whitespace();
        let duplicate = match words.next() {
            Some("element") => {
                properties.clear();
                let name = words.next().unwrap_or_default().to_owned();
                elements
                    .insert(name.clone(), number)
                    .map(|_| format!("element '{name}'"))
            }
            Some("property") => {
                let name = words.last().unwrap_or_default().to_owned();
                properties
                    .insert(name.clone(), number)
                    .map(|_| format!("property '{name}'"))
            }
            _ => None,
        };
        if let Some(what) = duplicate {
            return Err(LoadError::MalformedHeader {
                path: path.to_owned(),
                at: Location::Line(number),
                message: format!("{what} declared twice"),
            });
        }
    }
    Ok(elements)
}

/// Checks that the elements this reader uses have usable properties.
fn check_layout(
    header: &Header,
    path: &Path,
    element_line: &dyn Fn(&str) -> Location,
) -> Result<(), LoadError> {
    let fail = |element: &str, message: String| LoadError::MalformedHeader {
        path: path.to_owned(),
        at: element_line(element),
        message,
    };
    let Some(vertex) = header.elements.get("vertex") else {
        return Err(LoadError::MalformedHeader {
            path: path.to_owned(),
            at: Location::File,
            message: "no 'vertex' element".into(),
        });
    };
    for axis in ["x", "y", "z"] {
        match vertex.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            Some(PropertyType::List(..)) => {
                return Err(fail(
                    "vertex",
                    format!("vertex property '{axis}' is a list"),
                ));
            }
            None => return Err(fail("vertex", format!("vertex has no property '{axis}'"))),
        }
    }
    for name in ["face", "tristrips"] {
        let Some(def) = header.elements.get(name) else {
            continue;
        };
        let lists: Vec<&str> = INDEX_LIST_NAMES
            .iter()
            .copied()
            .filter(|n| def.properties.contains_key(*n))
            .collect();
        match lists.as_slice() {
            [] if def.count == 0 => {}
            [] => {
                return Err(fail(
                    name,
                    format!("element '{name}' has no 'vertex_indices' or 'vertex_index' list"),
                ));
            }
            [list] => match def.properties.get(*list).map(|p| &p.data_type) {
                Some(PropertyType::List(count, item)) if is_integer(count) && is_integer(item) => {}
                _ => {
                    return Err(fail(
                        name,
                        format!("'{name}' property '{list}' must be a list of integers"),
                    ));
                }
            },
            _ => {
                return Err(fail(
                    name,
                    format!("element '{name}' has both 'vertex_indices' and 'vertex_index'"),
                ));
            }
        }
    }
    Ok(())
}

const INDEX_LIST_NAMES: [&str; 2] = ["vertex_indices", "vertex_index"];

fn is_integer(t: &ScalarType) -> bool {
    !matches!(t, ScalarType::Float | ScalarType::Double)
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Refuses element counts the rest of the file cannot hold: binary entries need at least
/// their fixed-size part (scalars and list counts), ASCII entries at least one byte.
fn check_counts(
    header: &Header,
    payload_bytes: usize,
    path: &Path,
    element_line: &dyn Fn(&str) -> Location,
) -> Result<(), LoadError> {
    let mut needed: u128 = 0;
    for (name, def) in &header.elements {
        let minimum = match header.encoding {
            Encoding::Ascii => 1,
            _ => def
                .properties
                .values()
                .map(|p| match &p.data_type {
                    PropertyType::Scalar(t) | PropertyType::List(t, _) => scalar_size(t),
                })
                .sum::<u64>()
                .max(1),
        };
        needed += def.count as u128 * u128::from(minimum);
        if needed > payload_bytes as u128 + 1 {
            return Err(LoadError::CountExceedsFile {
                path: path.to_owned(),
                at: element_line(name),
                element: name.clone(),
                count: def.count as u64,
                bytes: payload_bytes,
            });
        }
    }
    Ok(())
}

/// What a payload error needs to name its place.
struct ElementContext<'a> {
    bytes: &'a [u8],
    path: &'a Path,
    def: &'a ElementDef,
    first_line: usize,
    encoding: Encoding,
}

impl ElementContext<'_> {
    /// Turns a payload error into a [`LoadError`] with element name and index, line or
    /// byte offset; `remaining` is the unread length when the error happened.
    fn error(&self, e: &ParseError, remaining: usize) -> LoadError {
        let ascii = self.encoding == Encoding::Ascii;
        let line = e.line().unwrap_or(self.first_line);
        let index = line.saturating_sub(self.first_line);
        let at = Location::Element {
            name: self.def.name.as_str().into(),
            index,
            line: ascii.then_some(line),
            byte_offset: (!ascii).then(|| self.bytes.len().saturating_sub(remaining)),
        };
        let path = self.path.to_owned();
        if e.kind() == ErrorKind::UnexpectedEof {
            return LoadError::UnexpectedEof {
                path,
                at,
                what: EndOf::File,
                expected: format!("{} '{}' entries", self.def.count, self.def.name),
            };
        }
        if ascii && let Some(text) = nth_line(self.bytes, line) {
            match diagnose_ascii(text, self.def) {
                Diagnosis::BadToken(token) => {
                    return LoadError::UnparsableNumber { path, at, token };
                }
                Diagnosis::NonFinite => {
                    return LoadError::NonFiniteCoordinate {
                        path,
                        at,
                        vertex: index,
                    };
                }
                Diagnosis::Missing(expected) => {
                    return LoadError::UnexpectedEof {
                        path,
                        at,
                        what: EndOf::Line,
                        expected,
                    };
                }
                Diagnosis::Unknown => {}
            }
        }
        LoadError::Malformed {
            path,
            at,
            message: flatten_message(&e.to_string()),
        }
    }
}

fn header_error(path: &Path, e: &ParseError) -> LoadError {
    let at = e.line().map_or(Location::File, Location::Line);
    if e.kind() == ErrorKind::UnexpectedEof {
        return LoadError::UnexpectedEof {
            path: path.to_owned(),
            at,
            what: EndOf::File,
            expected: "a complete PLY header ending in 'end_header'".into(),
        };
    }
    LoadError::MalformedHeader {
        path: path.to_owned(),
        at,
        message: flatten_message(&e.to_string()),
    }
}

/// One line of the crate's multi-line messages, at most 300 characters.
fn flatten_message(message: &str) -> String {
    let flat: String = message
        .split(['\n', '\t'])
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join("; ");
    if flat.chars().count() > 300 {
        let mut short: String = flat.chars().take(300).collect();
        short.push('…');
        short
    } else {
        flat
    }
}

/// The text of 1-based line `n`.
fn nth_line(bytes: &[u8], n: usize) -> Option<&[u8]> {
    bytes.split(|&b| b == b'\n').nth(n.checked_sub(1)?)
}

enum Diagnosis {
    BadToken(String),
    NonFinite,
    Missing(String),
    Unknown,
}

/// Re-reads a failing ASCII element line against its definition to name the problem.
fn diagnose_ascii(text: &[u8], def: &ElementDef) -> Diagnosis {
    let mut tokens = crate::text::Tokens::new(text);
    let vertex = def.name == "vertex";
    for (name, p) in &def.properties {
        let missing = || Diagnosis::Missing(format!("property '{name}'"));
        match &p.data_type {
            PropertyType::Scalar(t) => {
                let Some(token) = tokens.next() else {
                    return missing();
                };
                if vertex
                    && matches!(name.as_str(), "x" | "y" | "z")
                    && crate::text::parse_f64(token).is_some_and(|v| !v.is_finite())
                {
                    return Diagnosis::NonFinite;
                }
                if !scalar_ok(token, t) {
                    return Diagnosis::BadToken(token_text(token));
                }
            }
            PropertyType::List(count_type, item) => {
                let Some(token) = tokens.next() else {
                    return missing();
                };
                if !scalar_ok(token, count_type) {
                    return Diagnosis::BadToken(token_text(token));
                }
                let Some(n) = std::str::from_utf8(token)
                    .ok()
                    .and_then(|s| s.parse::<usize>().ok())
                else {
                    return Diagnosis::Unknown;
                };
                for k in 0..n {
                    let Some(token) = tokens.next() else {
                        return Diagnosis::Missing(format!("item {k} of the {n} of list '{name}'"));
                    };
                    if !scalar_ok(token, item) {
                        return Diagnosis::BadToken(token_text(token));
                    }
                }
            }
        }
    }
    Diagnosis::Unknown
}

/// Whether `token` is a PLY ASCII number (`[-+]?[0-9]+(.[0-9]+)?([eE][-+]?[0-9]+)?`, the
/// parser's grammar) that fits scalar type `t`.
fn scalar_ok(token: &[u8], t: &ScalarType) -> bool {
    let Ok(s) = std::str::from_utf8(token) else {
        return false;
    };
    if !ply_number_syntax(token) {
        return false;
    }
    match t {
        ScalarType::Char => s.parse::<i8>().is_ok(),
        ScalarType::UChar => s.parse::<u8>().is_ok(),
        ScalarType::Short => s.parse::<i16>().is_ok(),
        ScalarType::UShort => s.parse::<u16>().is_ok(),
        ScalarType::Int => s.parse::<i32>().is_ok(),
        ScalarType::UInt => s.parse::<u32>().is_ok(),
        ScalarType::Float => s.parse::<f32>().is_ok(),
        ScalarType::Double => s.parse::<f64>().is_ok(),
    }
}

fn ply_number_syntax(token: &[u8]) -> bool {
    let mut rest = token;
    let digits = |r: &mut &[u8]| {
        let n = r.iter().take_while(|b| b.is_ascii_digit()).count();
        *r = &r[n..];
        n > 0
    };
    if let [b'-' | b'+', tail @ ..] = rest {
        rest = tail;
    }
    if !digits(&mut rest) {
        return false;
    }
    if let [b'.', tail @ ..] = rest {
        rest = tail;
        if !digits(&mut rest) {
            return false;
        }
    }
    if let [b'e' | b'E', tail @ ..] = rest {
        rest = tail;
        if let [b'-' | b'+', tail @ ..] = rest {
            rest = tail;
        }
        if !digits(&mut rest) {
            return false;
        }
    }
    rest.is_empty()
}

/// Turns `face` and `tristrips` lists into triangles, checking every index.
struct FaceDecoder<'a> {
    path: &'a Path,
    vertex_count: usize,
    sink: FaceSink,
    strip_skipped: usize,
    polygon: Vec<u32>,
}

impl FaceDecoder<'_> {
    fn out_of_range(&self, at: Location, index: i64) -> LoadError {
        LoadError::IndexOutOfRange {
            path: self.path.to_owned(),
            at,
            face: self.sink.faces,
            index,
            vertex_count: self.vertex_count,
        }
    }

    fn checked(&self, index: i64, at: &Location) -> Result<u32, LoadError> {
        match u32::try_from(index) {
            Ok(i) if (i as usize) < self.vertex_count => Ok(i),
            _ => Err(self.out_of_range(at.clone(), index)),
        }
    }

    fn too_many(&self, at: Location) -> LoadError {
        LoadError::Malformed {
            path: self.path.to_owned(),
            at,
            message: "more faces than 32-bit face indices can number".into(),
        }
    }

    fn face(&mut self, list: &FaceElem, at: Location) -> Result<(), LoadError> {
        if list.list.len() < 3 {
            return Err(LoadError::FaceTooSmall {
                path: self.path.to_owned(),
                at,
                face: self.sink.faces,
                vertices: list.list.len(),
            });
        }
        let mut polygon = std::mem::take(&mut self.polygon);
        polygon.clear();
        let mut result = Ok(());
        list.list.for_each(|index| {
            if result.is_ok() {
                match self.checked(index, &at) {
                    Ok(i) => polygon.push(i),
                    Err(e) => result = Err(e),
                }
            }
        });
        result?;
        let pushed = self.sink.push_polygon(&polygon);
        self.polygon = polygon;
        if pushed {
            Ok(())
        } else {
            Err(self.too_many(at))
        }
    }

    fn strip(&mut self, list: &FaceElem, at: Location) -> Result<(), LoadError> {
        let restart_u32 = matches!(list.list, IndexList::U32(_));
        let mut run: [u32; 2] = [0; 2];
        let mut run_len = 0usize;
        let mut result = Ok(());
        list.list.for_each(|index| {
            if result.is_err() {
                return;
            }
            if index == -1 || (restart_u32 && index == i64::from(u32::MAX)) {
                run_len = 0;
                return;
            }
            let c = match self.checked(index, &at) {
                Ok(c) => c,
                Err(e) => {
                    result = Err(e);
                    return;
                }
            };
            if run_len >= 2 {
                let k = run_len - 2;
                let [a, b] = run;
                let triangle = if k.is_multiple_of(2) {
                    [a, b, c]
                } else {
                    [b, a, c]
                };
                if a == b || b == c || a == c {
                    self.strip_skipped += 1;
                } else if !self.sink.push_triangle(triangle) {
                    result = Err(self.too_many(at.clone()));
                    return;
                }
                run = [b, c];
            } else {
                run[run_len] = c;
            }
            run_len += 1;
        });
        result
    }
}

/// Destination for `vertex` entries: x, y, z of any numeric type.
struct VertexElem {
    p: [f64; 3],
}

impl VertexElem {
    fn set(&mut self, name: &str, value: f64) -> PropertyAccessResult {
        let axis = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return PropertyAccessResult::Ignored,
        };
        self.p[axis] = value;
        PropertyAccessResult::Set
    }
}

impl PropertyAccess for VertexElem {
    fn new() -> Self {
        VertexElem { p: [0.0; 3] }
    }
    fn set_char(&mut self, name: &str, v: i8) -> PropertyAccessResult {
        self.set(name, f64::from(v))
    }
    fn set_uchar(&mut self, name: &str, v: u8) -> PropertyAccessResult {
        self.set(name, f64::from(v))
    }
    fn set_short(&mut self, name: &str, v: i16) -> PropertyAccessResult {
        self.set(name, f64::from(v))
    }
    fn set_ushort(&mut self, name: &str, v: u16) -> PropertyAccessResult {
        self.set(name, f64::from(v))
    }
    fn set_int(&mut self, name: &str, v: i32) -> PropertyAccessResult {
        self.set(name, f64::from(v))
    }
    fn set_uint(&mut self, name: &str, v: u32) -> PropertyAccessResult {
        self.set(name, f64::from(v))
    }
    fn set_float(&mut self, name: &str, v: f32) -> PropertyAccessResult {
        self.set(name, f64::from(v))
    }
    fn set_double(&mut self, name: &str, v: f64) -> PropertyAccessResult {
        self.set(name, v)
    }
}

/// An index list as stored in the file.
#[derive(Default)]
enum IndexList {
    #[default]
    Empty,
    I8(Vec<i8>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    I32(Vec<i32>),
    U32(Vec<u32>),
}

impl IndexList {
    fn len(&self) -> usize {
        match self {
            IndexList::Empty => 0,
            IndexList::I8(v) => v.len(),
            IndexList::U8(v) => v.len(),
            IndexList::I16(v) => v.len(),
            IndexList::U16(v) => v.len(),
            IndexList::I32(v) => v.len(),
            IndexList::U32(v) => v.len(),
        }
    }

    fn for_each(&self, mut f: impl FnMut(i64)) {
        match self {
            IndexList::Empty => {}
            IndexList::I8(v) => v.iter().for_each(|&i| f(i64::from(i))),
            IndexList::U8(v) => v.iter().for_each(|&i| f(i64::from(i))),
            IndexList::I16(v) => v.iter().for_each(|&i| f(i64::from(i))),
            IndexList::U16(v) => v.iter().for_each(|&i| f(i64::from(i))),
            IndexList::I32(v) => v.iter().for_each(|&i| f(i64::from(i))),
            IndexList::U32(v) => v.iter().for_each(|&i| f(i64::from(i))),
        }
    }
}

/// Destination for `face` / `tristrips` entries: the index list, filled in place.
#[derive(Default)]
struct FaceElem {
    list: IndexList,
}

fn wanted(name: &str) -> bool {
    INDEX_LIST_NAMES.contains(&name)
}

macro_rules! begin_list {
    ($method:ident, $t:ty, $variant:ident) => {
        fn $method(&mut self, name: &str, _len: usize) -> BeginList<'_, $t> {
            if !wanted(name) {
                return BeginList::UseSetter;
            }
            self.list = IndexList::$variant(Vec::new());
            match &mut self.list {
                IndexList::$variant(v) => BeginList::Fill(v),
                _ => BeginList::UnsupportedType,
            }
        }
    };
}

impl PropertyAccess for FaceElem {
    fn new() -> Self {
        FaceElem::default()
    }
    begin_list!(begin_list_char, i8, I8);
    begin_list!(begin_list_uchar, u8, U8);
    begin_list!(begin_list_short, i16, I16);
    begin_list!(begin_list_ushort, u16, U16);
    begin_list!(begin_list_int, i32, I32);
    begin_list!(begin_list_uint, u32, U32);
}

/// Destination for elements this reader does not use.
struct Ignored;

impl PropertyAccess for Ignored {
    fn new() -> Self {
        Ignored
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(bytes: &[u8]) -> Result<RawMesh, LoadError> {
        parse_ply(bytes, Path::new("test.ply"))
    }

    const ASCII_QUAD: &str = "ply\nformat ascii 1.0\ncomment a square\nelement vertex 4\n\
        property float x\nproperty float y\nproperty double z\nproperty uchar red\n\
        element face 2\nproperty list uchar int vertex_indices\nproperty int flags\n\
        element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n\
        0 0 0 255\n1 0 0 255\n1 1 0.5 255\n0 1 0 255\n3 0 1 2 7\n4 0 2 3 1 7\n0 1\n";

    #[test]
    fn ascii_with_extra_properties_and_elements() {
        let m = parse(ASCII_QUAD.as_bytes()).unwrap();
        assert_eq!(m.format, MeshFormat::PlyAscii);
        assert_eq!(
            m.positions,
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.5],
                [0.0, 1.0, 0.0]
            ]
        );
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 3, 1]]);
        assert_eq!(m.triangle_to_input, vec![0, 1, 1]);
        assert_eq!(m.input_faces, 2);
    }

    #[test]
    fn integer_coordinates() {
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty int x\nproperty uchar y\n\
                    property short z\nelement face 1\nproperty list uchar uint vertex_indices\n\
                    end_header\n-5 0 0\n1 255 0\n0 1 -7\n3 0 1 2\n";
        let m = parse(text.as_bytes()).unwrap();
        assert_eq!(
            m.positions,
            vec![[-5.0, 0.0, 0.0], [1.0, 255.0, 0.0], [0.0, 1.0, -7.0]]
        );
    }

    /// Writes a binary PLY: 4 vertices (float x y z + an ignored uchar), faces as
    /// `list <count_type> <index_type> <name>`, in the requested byte order.
    fn binary(big_endian: bool, count_type: &str, index_type: &str, name: &str) -> Vec<u8> {
        let format = if big_endian {
            "binary_big_endian"
        } else {
            "binary_little_endian"
        };
        let mut out = format!(
            "ply\nformat {format} 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
             property float z\nproperty uchar alpha\nelement face 2\n\
             property list {count_type} {index_type} {name}\nend_header\n"
        )
        .into_bytes();
        let f32b = |v: f32| {
            if big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        for p in [
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 2.5],
        ] {
            for c in p {
                out.extend_from_slice(&f32b(c));
            }
            out.push(7);
        }
        let int = |v: u32, t: &str| -> Vec<u8> {
            match (t, big_endian) {
                ("uchar" | "uint8" | "char" | "int8", _) => vec![v as u8],
                ("ushort" | "uint16" | "short" | "int16", false) => {
                    (v as u16).to_le_bytes().to_vec()
                }
                ("ushort" | "uint16" | "short" | "int16", true) => {
                    (v as u16).to_be_bytes().to_vec()
                }
                (_, false) => v.to_le_bytes().to_vec(),
                (_, true) => v.to_be_bytes().to_vec(),
            }
        };
        for face in [&[0u32, 1, 2][..], &[0, 2, 3]] {
            out.extend(int(face.len() as u32, count_type));
            for &i in face {
                out.extend(int(i, index_type));
            }
        }
        out
    }

    #[test]
    fn binary_both_endians_and_list_types() {
        for big in [false, true] {
            for (count, index) in [
                ("uchar", "int"),
                ("uchar", "uint"),
                ("int", "int"),
                ("ushort", "ushort"),
                ("uint8", "uint32"),
                ("char", "short"),
                ("int16", "int32"),
                ("uchar", "uchar"),
            ] {
                let m = parse(&binary(big, count, index, "vertex_indices"))
                    .unwrap_or_else(|e| panic!("{big} {count} {index}: {e}"));
                let want = if big {
                    MeshFormat::PlyBinaryBigEndian
                } else {
                    MeshFormat::PlyBinaryLittleEndian
                };
                assert_eq!(m.format, want);
                assert_eq!(m.positions[3], [0.0, 1.0, 2.5], "{big} {count} {index}");
                assert_eq!(
                    m.triangles,
                    vec![[0, 1, 2], [0, 2, 3]],
                    "{big} {count} {index}"
                );
            }
        }
    }

    #[test]
    fn vertex_index_name() {
        let m = parse(&binary(false, "uchar", "int", "vertex_index")).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let text = ASCII_QUAD.replace("vertex_indices", "vertex_index");
        assert_eq!(parse(text.as_bytes()).unwrap().triangles.len(), 3);
    }

    #[test]
    fn tristrips_with_restarts() {
        // 6 vertices; strip 0 1 2 3 -1 2 3 4 4 5: first run gives (0,1,2), (2,1,3);
        // second run gives (2,3,4), (4,3,4) skipped (repeated), (4,4,5) skipped.
        let text = "ply\nformat ascii 1.0\nelement vertex 6\nproperty float x\nproperty float y\n\
                    property float z\nelement tristrips 2\nproperty list int int vertex_indices\n\
                    end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n2 0 0\n2 1 0\n\
                    10 0 1 2 3 -1 2 3 4 4 5\n5 5 4 3 2 1\n";
        let m = parse(text.as_bytes()).unwrap();
        assert_eq!(
            m.triangles,
            vec![
                [0, 1, 2],
                [2, 1, 3],
                [2, 3, 4],
                [5, 4, 3],
                [3, 4, 2],
                [3, 2, 1]
            ]
        );
        assert_eq!(m.triangle_to_input, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(m.input_faces, 6);
        assert_eq!(m.strip_degenerate_triangles_skipped, 2);

        // binary little-endian strip with uint indices and 0xFFFFFFFF restart
        let mut bytes =
            b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\n\
            property float y\nproperty float z\nelement tristrips 1\n\
            property list int uint vertex_indices\nend_header\n"
                .to_vec();
        for p in [
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ] {
            for c in p {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
        }
        let strip: [u32; 8] = [0, 1, 2, 3, u32::MAX, 3, 2, 1];
        bytes.extend_from_slice(&(strip.len() as i32).to_le_bytes());
        for i in strip {
            bytes.extend_from_slice(&i.to_le_bytes());
        }
        let m = parse(&bytes).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [2, 1, 3], [3, 2, 1]]);
    }

    #[test]
    fn errors_name_element_and_position() {
        // truncated binary: the second face is cut
        let mut bytes = binary(false, "uchar", "int", "vertex_indices");
        bytes.truncate(bytes.len() - 3);
        let e = parse(&bytes).unwrap_err();
        match &e {
            LoadError::UnexpectedEof {
                at:
                    Location::Element {
                        name,
                        index,
                        line,
                        byte_offset,
                    },
                ..
            } => {
                assert_eq!((&**name, *index, *line), ("face", 1, None));
                assert_eq!(*byte_offset, Some(bytes.len()));
            }
            other => panic!("{other}"),
        }
        // truncated ASCII: missing the edge line
        let text = ASCII_QUAD.trim_end_matches("0 1\n");
        let e = parse(text.as_bytes()).unwrap_err();
        assert!(matches!(e, LoadError::UnexpectedEof { .. }), "{e}");
        // bad number on line 18 (the second vertex)
        let text = ASCII_QUAD.replace("1 0 0 255", "1 zz 0 255");
        let e = parse(text.as_bytes()).unwrap_err();
        match &e {
            LoadError::UnparsableNumber {
                at: Location::Element {
                    name, index, line, ..
                },
                token,
                ..
            } => {
                assert_eq!(
                    (&**name, *index, *line, token.as_str()),
                    ("vertex", 1, Some(17), "zz")
                );
            }
            other => panic!("{other}"),
        }
        assert!(
            e.to_string()
                .contains("test.ply: element 'vertex' #1 (line 17)"),
            "{e}"
        );
        // ASCII nan coordinate
        let text = ASCII_QUAD.replace("1 1 0.5 255", "1 nan 0.5 255");
        let e = parse(text.as_bytes()).unwrap_err();
        assert!(
            matches!(e, LoadError::NonFiniteCoordinate { vertex: 2, .. }),
            "{e}"
        );
        // binary NaN coordinate
        let mut bytes = binary(true, "uchar", "int", "vertex_indices");
        let start = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        bytes[start + 13 + 4..start + 13 + 8].copy_from_slice(&f32::NAN.to_be_bytes());
        let e = parse(&bytes).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::NonFiniteCoordinate {
                    vertex: 1,
                    at: Location::Element { index: 1, .. },
                    ..
                }
            ),
            "{e}"
        );
        // index out of range
        let text = ASCII_QUAD.replace("3 0 1 2 7", "3 0 1 4 7");
        let e = parse(text.as_bytes()).unwrap_err();
        assert!(
            matches!(
                &e,
                LoadError::IndexOutOfRange {
                    face: 0,
                    index: 4,
                    vertex_count: 4,
                    at: Location::Element { line: Some(20), .. },
                    ..
                }
            ),
            "{e}"
        );
        // face with 2 vertices
        let text = ASCII_QUAD.replace("3 0 1 2 7", "2 0 1 7");
        let e = parse(text.as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::FaceTooSmall {
                    face: 0,
                    vertices: 2,
                    ..
                }
            ),
            "{e}"
        );
        // list shorter than its count
        let text = ASCII_QUAD.replace("3 0 1 2 7", "3 0 1");
        let e = parse(text.as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::UnexpectedEof {
                    what: EndOf::Line,
                    ..
                }
            ),
            "{e}"
        );
        // malformed header
        let e = parse(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty flot x\nend_header\n")
            .unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::MalformedHeader {
                    at: Location::Line(4),
                    ..
                }
            ),
            "{e}"
        );
        let e = parse(b"plx\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::MalformedHeader {
                    at: Location::Line(1),
                    ..
                }
            ),
            "{e}"
        );
        let e = parse(b"ply\nformat ascii 1.0\nelement vertex 1\n").unwrap_err();
        assert!(matches!(e, LoadError::UnexpectedEof { .. }), "{e}");
        let dup = ASCII_QUAD.replace("property double z", "property double x");
        let e = parse(dup.as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::MalformedHeader {
                    at: Location::Line(7),
                    ..
                }
            ),
            "{e}"
        );
        let no_z = ASCII_QUAD.replace("property double z", "property double w");
        let e = parse(no_z.as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::MalformedHeader {
                    at: Location::Line(4),
                    ..
                }
            ),
            "{e}"
        );
        let float_list = ASCII_QUAD.replace("list uchar int", "list uchar float");
        let e = parse(float_list.as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::MalformedHeader {
                    at: Location::Line(9),
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn huge_counts_are_refused_without_allocating() {
        for format in ["ascii", "binary_little_endian"] {
            let mut bytes = format!(
                "ply\nformat {format} 1.0\nelement vertex 1000000000000\nproperty float x\n\
                 property float y\nproperty float z\nend_header\n"
            )
            .into_bytes();
            bytes.extend_from_slice(&[b'0'; 100]);
            let e = parse(&bytes).unwrap_err();
            assert!(
                matches!(
                    &e,
                    LoadError::CountExceedsFile {
                        count: 1_000_000_000_000,
                        at: Location::Line(3),
                        ..
                    }
                ),
                "{format}: {e}"
            );
        }
        // an element with no properties and a huge count
        let bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n\
            property float y\nproperty float z\nelement nothing 999999999999\nend_header\n";
        let e = parse(bytes).unwrap_err();
        assert!(matches!(e, LoadError::CountExceedsFile { .. }), "{e}");
        // a list claiming 4 billion entries in a small file
        let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n\
            property float y\nproperty float z\nelement face 1\nproperty list uint int vertex_indices\n\
            end_header\n"
            .to_vec();
        bytes.extend_from_slice(&u32::MAX.to_le_bytes());
        bytes.extend_from_slice(&[0u8; 40]);
        let e = parse(&bytes).unwrap_err();
        assert!(matches!(e, LoadError::UnexpectedEof { .. }), "{e}");
    }

    #[test]
    fn number_syntax() {
        for ok in ["1", "-1", "+2.5", "3e-4", "1.0E+3"] {
            assert!(ply_number_syntax(ok.as_bytes()), "{ok}");
        }
        for bad in ["", "-", ".5", "5.", "nan", "1e", "1x"] {
            assert!(!ply_number_syntax(bad.as_bytes()), "{bad}");
        }
    }
}
