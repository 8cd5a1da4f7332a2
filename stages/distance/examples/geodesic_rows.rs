//! Writes what `benches/reference/heat_vs_exact.py` compares against exact polyhedral
//! geodesics: a mesh as the loader cleans it (unit area, OFF), strided sources, and the
//! heat-method distance rows from them at each heat time given.
//!
//! ```sh
//! cargo run --release -p diffsym-distance --example geodesic_rows -- MESH OUT_DIR [SOURCES] [FACTOR...]
//! ```
//!
//! OUT_DIR gets `mesh.off`, `sources.txt` (one vertex a line) and, per time factor F (t = F h²,
//! default `HeatParams`' own), `heat_F.txt` (one row of distances per source, unit-area units).

use std::fmt::Write as _;
use std::path::PathBuf;

use diffsym_distance::{HeatGeodesic, HeatParams};
use faer::Par;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [mesh_path, out, rest @ ..] = args.as_slice() else {
        return Err("usage: geodesic_rows MESH OUT_DIR [SOURCES] [FACTOR...]".into());
    };
    let count: usize = rest.first().map(|s| s.parse()).transpose()?.unwrap_or(12);
    let factors: Vec<f64> = match rest.get(1..) {
        Some(list) if !list.is_empty() => {
            list.iter().map(|s| s.parse()).collect::<Result<_, _>>()?
        }
        _ => vec![HeatParams::default().time_factor],
    };
    let mesh = diffsym_loader::load_mesh(&PathBuf::from(mesh_path))?;
    let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles)?;
    let scale = 1.0 / operators.input_area.sqrt();
    let out = PathBuf::from(out);
    std::fs::create_dir_all(&out)?;
    let mut off = format!("OFF\n{} {} 0\n", mesh.positions.len(), mesh.triangles.len());
    for p in &mesh.positions {
        writeln!(off, "{} {} {}", p[0] * scale, p[1] * scale, p[2] * scale)?;
    }
    for t in &mesh.triangles {
        writeln!(off, "3 {} {} {}", t[0], t[1], t[2])?;
    }
    std::fs::write(out.join("mesh.off"), off)?;
    let n = mesh.positions.len();
    let sources: Vec<u32> = (0..count).map(|i| (i * n / count) as u32).collect();
    let listed: String = sources.iter().map(|s| format!("{s}\n")).collect();
    std::fs::write(out.join("sources.txt"), listed)?;
    for factor in factors {
        let params = HeatParams {
            time_factor: factor,
            ..HeatParams::default()
        };
        let geodesic = HeatGeodesic::new(
            &mesh.positions,
            &mesh.triangles,
            &operators,
            &params,
            Par::Seq,
        )?;
        let mut text = String::new();
        for row in geodesic.distances(&sources) {
            let line: Vec<String> = row.iter().map(|d| format!("{d:.9}")).collect();
            writeln!(text, "{}", line.join(" "))?;
        }
        std::fs::write(out.join(format!("heat_{factor}.txt")), text)?;
    }
    Ok(())
}
