//! The run's `report.html`: one static page that opens from disk (no server, no network, no
//! script): a table of meshes with their symmetries, distortions, timings, thumbnails and
//! links to their files, each mesh's symmetry-space picture, and the per-stage metrics
//! table. Links and images are relative to the report's folder; a link whose file is missing
//! is left out (with a warning), so the page never points at nothing.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::ReportError;
use crate::atomic::write_atomically;
use crate::plane::ReflectionPlane;

/// A file of the run, relative to the report's folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// What the link says (e.g. "asymmetry.ply").
    pub label: String,
    /// Path relative to the report's folder, with `/` separators.
    pub href: String,
}

/// One symmetry of a mesh, as the table shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct SymmetryRow {
    /// Rank, 0 for the identity (the id in `summary.json`).
    pub id: usize,
    /// "identity", "reflection" or "other".
    pub kind: String,
    /// The ranking distortion (eq. 6 or its robust form), relative to the search's scale.
    pub distortion: f64,
    /// Global asymmetry (eq. 8) of the dense map, when it was refined.
    pub global_asymmetry: Option<f64>,
    /// The reflection plane (fig. 4), for reflections.
    pub plane: Option<ReflectionPlane>,
    /// Angle in degrees between this plane and the ground truth's, when known.
    pub plane_error_degrees: Option<f64>,
    /// Picture of this symmetry (relative path), if drawn.
    pub picture: Option<String>,
}

/// One mesh of the run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshReport {
    /// The mesh id (its input path made file-name safe).
    pub id: String,
    /// Vertices in the input file.
    pub vertices: usize,
    /// Faces in the input file.
    pub faces: usize,
    /// Ranked symmetries.
    pub symmetries: Vec<SymmetryRow>,
    /// Seconds per stage, in pipeline order.
    pub timings: Vec<(String, f64)>,
    /// Small picture shown in the table (relative path).
    pub thumbnail: Option<String>,
    /// The mesh's files: PLY, PNG, JSON, Arrow.
    pub files: Vec<Link>,
    /// The symmetry-space picture (sec. 3.3: fig. 5, or an ε sweep as in fig. 6), shown in
    /// the page's symmetry-space section with its label as caption.
    pub space_picture: Option<Link>,
    /// Why the mesh failed, if it did (stage and message).
    pub failure: Option<String>,
}

/// A table of numbers with named columns: the runtime's per-stage metrics.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MetricsTable {
    /// Column headers, the first naming the row labels' column.
    pub columns: Vec<String>,
    /// One row per stage: its label, then one cell per further column.
    pub rows: Vec<Vec<String>>,
}

/// Everything `report.html` shows about one run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunReport {
    /// Page title and heading.
    pub title: String,
    /// One line under the heading (parameters, totals).
    pub summary: String,
    /// The meshes, in the order to show them.
    pub meshes: Vec<MeshReport>,
    /// Per-stage metrics of the run.
    pub stage_metrics: MetricsTable,
    /// Run-wide files (e.g. error curves), shown above the tables.
    pub run_files: Vec<Link>,
}

/// Writes `folder/report.html` for `report`, atomically, and returns its path. Links and
/// pictures whose files do not exist under `folder` are left out.
pub fn write_report_html(folder: &Path, report: &RunReport) -> Result<PathBuf, ReportError> {
    let path = folder.join("report.html");
    let page = report_html(report, |href| {
        let exists = folder.join(href).is_file();
        if !exists {
            tracing::warn!(href, "report link left out: no such file");
        }
        exists
    });
    write_atomically(&path, page.as_bytes())?;
    Ok(path)
}

/// The page's HTML; `exists(href)` says whether a linked file is there to link to.
pub fn report_html(report: &RunReport, exists: impl Fn(&str) -> bool) -> String {
    let mut page = String::new();
    let title = escape(&report.title);
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{title}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body>\n<h1>{title}</h1>\n<p>{}</p>\n",
        escape(&report.summary)
    );
    let run_links = links(&report.run_files, &exists);
    if !run_links.is_empty() {
        let _ = writeln!(page, "<p class=\"files\">{run_links}</p>");
        for link in report
            .run_files
            .iter()
            .filter(|l| is_picture(&l.href) && exists(&l.href))
        {
            let _ = writeln!(
                page,
                "<img class=\"plot\" src=\"{}\" alt=\"{}\">",
                escape(&link.href),
                escape(&link.label)
            );
        }
    }
    page.push_str(
        "<h2>Meshes</h2>\n<table id=\"meshes\">\n<tr><th>mesh</th><th>vertices</th><th>faces</th>\
         <th>picture</th><th>symmetries</th><th>timings (s)</th><th>files</th></tr>\n",
    );
    for mesh in &report.meshes {
        mesh_row(&mut page, mesh, &exists);
    }
    page.push_str("</table>\n");
    let spaces: Vec<(&str, &Link)> = report
        .meshes
        .iter()
        .filter_map(|m| Some((m.id.as_str(), m.space_picture.as_ref()?)))
        .filter(|(_, link)| exists(&link.href))
        .collect();
    if !spaces.is_empty() {
        page.push_str("<h2>Symmetry space</h2>\n");
        for (id, link) in spaces {
            let href = escape(&link.href);
            let _ = writeln!(
                page,
                "<figure id=\"space-{}\"><a href=\"{href}\"><img class=\"space\" src=\"{href}\" alt=\"symmetry space of {}\"></a>\
                 <figcaption>{}</figcaption></figure>",
                escape(id),
                escape(id),
                escape(&link.label)
            );
        }
    }
    page.push_str("<h2>Stage metrics</h2>\n<table id=\"stages\">\n<tr>");
    for column in &report.stage_metrics.columns {
        let _ = write!(page, "<th>{}</th>", escape(column));
    }
    page.push_str("</tr>\n");
    for row in &report.stage_metrics.rows {
        page.push_str("<tr>");
        for cell in row {
            let _ = write!(page, "<td>{}</td>", escape(cell));
        }
        page.push_str("</tr>\n");
    }
    page.push_str("</table>\n</body>\n</html>\n");
    page
}

/// The table row of one mesh.
fn mesh_row(page: &mut String, mesh: &MeshReport, exists: &impl Fn(&str) -> bool) {
    let id = escape(&mesh.id);
    let _ = write!(
        page,
        "<tr id=\"mesh-{id}\"><td class=\"id\">{id}</td><td>{}</td><td>{}</td><td>",
        mesh.vertices, mesh.faces
    );
    if let Some(thumb) = mesh.thumbnail.as_deref().filter(|t| exists(t)) {
        let thumb = escape(thumb);
        let _ = write!(
            page,
            "<a href=\"{thumb}\"><img class=\"thumb\" src=\"{thumb}\" alt=\"{id}\"></a>"
        );
    }
    page.push_str("</td><td>");
    if let Some(failure) = &mesh.failure {
        let _ = write!(
            page,
            "<span class=\"failed\">failed: {}</span>",
            escape(failure)
        );
    } else {
        page.push_str("<table class=\"symmetries\"><tr><th>#</th><th>kind</th><th>distortion</th>\
                       <th>asymmetry</th><th>plane (normal; offset; RMS)</th><th>plane error</th></tr>");
        for s in &mesh.symmetries {
            symmetry_row(page, s, exists);
        }
        page.push_str("</table>");
    }
    page.push_str("</td><td>");
    for (stage, seconds) in &mesh.timings {
        let _ = write!(page, "{}&nbsp;{seconds:.3}<br>", escape(stage));
    }
    let _ = writeln!(page, "</td><td>{}</td></tr>", links(&mesh.files, exists));
}

/// One line of a mesh's symmetry table.
fn symmetry_row(page: &mut String, s: &SymmetryRow, exists: &impl Fn(&str) -> bool) {
    let optional = |x: Option<f64>, digits: usize| {
        x.map_or_else(|| "–".to_string(), |x| format!("{x:.digits$}"))
    };
    let kind = match s.picture.as_deref().filter(|p| exists(p)) {
        Some(p) => format!("<a href=\"{}\">{}</a>", escape(p), escape(&s.kind)),
        None => escape(&s.kind),
    };
    let plane = s.plane.map_or_else(
        || "–".to_string(),
        |p| {
            format!(
                "({:.3}, {:.3}, {:.3}); {:.4}; {:.4}",
                p.normal[0], p.normal[1], p.normal[2], p.offset, p.rms_mirror_distance
            )
        },
    );
    let _ = write!(
        page,
        "<tr><td>{}</td><td>{kind}</td><td>{:.4}</td><td>{}</td><td>{plane}</td><td>{}</td></tr>",
        s.id,
        s.distortion,
        optional(s.global_asymmetry, 4),
        s.plane_error_degrees
            .map_or_else(|| "–".to_string(), |d| format!("{d:.2}°")),
    );
}

/// Links to the files that exist, separated by line breaks.
fn links(files: &[Link], exists: &impl Fn(&str) -> bool) -> String {
    files
        .iter()
        .filter(|l| exists(&l.href))
        .map(|l| format!("<a href=\"{}\">{}</a>", escape(&l.href), escape(&l.label)))
        .collect::<Vec<_>>()
        .join("<br>")
}

/// True for files the page can show as an image.
fn is_picture(href: &str) -> bool {
    href.to_ascii_lowercase().ends_with(".png")
}

/// Text made safe inside HTML elements and quoted attributes.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// The page's only styling: readable tables, small thumbnails.
const STYLE: &str = "body{font-family:sans-serif;margin:1.5em;color:#222}\
table{border-collapse:collapse;margin-bottom:1.5em}\
th,td{border:1px solid #bbb;padding:4px 8px;vertical-align:top;text-align:left}\
th{background:#eee}table.symmetries td,table.symmetries th{border-color:#ddd;font-size:90%}\
img.thumb{max-width:240px;max-height:140px}img.plot{max-width:45%;margin:0 1em 1em 0}\
img.space{max-width:100%;max-height:420px}figure{margin:0 0 1.5em 0}\
.failed{color:#b00}td.id{font-family:monospace}";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_in_text() {
        assert_eq!(escape("a<b>&\"c'"), "a&lt;b&gt;&amp;&quot;c&#39;");
    }

    #[test]
    fn leaves_out_links_to_missing_files() {
        let report = RunReport {
            title: "run".into(),
            meshes: vec![MeshReport {
                id: "cat0".into(),
                files: vec![
                    Link {
                        label: "here".into(),
                        href: "cat0/here.ply".into(),
                    },
                    Link {
                        label: "gone".into(),
                        href: "cat0/gone.ply".into(),
                    },
                ],
                ..Default::default()
            }],
            ..Default::default()
        };
        let page = report_html(&report, |href| href == "cat0/here.ply");
        assert!(page.contains("<a href=\"cat0/here.ply\">here</a>"));
        assert!(!page.contains("gone"));
        assert!(page.contains("<tr id=\"mesh-cat0\">"));
        assert!(
            !page.contains("Symmetry space"),
            "no section without a picture"
        );
    }

    #[test]
    fn the_symmetry_space_picture_is_shown_with_its_caption() {
        let space = Link {
            label: "ε 0.10: 12 maps; ε 0.30: 400 maps".into(),
            href: "cat0/symmetry-space.png".into(),
        };
        let report = RunReport {
            meshes: vec![
                MeshReport {
                    id: "cat0".into(),
                    space_picture: Some(space.clone()),
                    ..Default::default()
                },
                MeshReport {
                    id: "cat1".into(),
                    space_picture: Some(Link {
                        href: "cat1/symmetry-space.png".into(),
                        ..space
                    }),
                    ..Default::default()
                },
            ],
            ..Default::default()
        };
        let page = report_html(&report, |href| href.starts_with("cat0/"));
        assert!(page.contains("<h2>Symmetry space</h2>"));
        assert!(page.contains(
            "<figure id=\"space-cat0\"><a href=\"cat0/symmetry-space.png\"><img class=\"space\" src=\"cat0/symmetry-space.png\""
        ));
        assert!(page.contains("<figcaption>ε 0.10: 12 maps; ε 0.30: 400 maps</figcaption>"));
        assert!(
            !page.contains("cat1/symmetry-space.png"),
            "a missing picture is left out"
        );
    }
}
