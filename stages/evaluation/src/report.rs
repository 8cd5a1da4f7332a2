//! Per-mesh results, their aggregates, and the files `diffsym eval` leaves in the results
//! folder: `eval.csv` (a row per mesh) and `curves.csv` (a row per Princeton threshold, a
//! column per mesh), both written atomically (a temporary file in the same folder, renamed).

use std::io::Write;
use std::path::Path;

use crate::EvaluationError;
use crate::curve::ErrorCurve;
use crate::score::MeshScore;

/// One mesh's evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MeshEvaluation {
    /// The mesh id (results folder name).
    pub id: String,
    /// The mesh's path in the data folder, e.g. `tosca/cat0.off`.
    pub name: String,
    /// Seconds the run took, when its summary says.
    pub run_seconds: Option<f64>,
    /// Seconds the evaluation took (load, operators, geodesic fields).
    pub eval_seconds: f64,
    /// The scores.
    pub score: MeshScore,
}

impl MeshEvaluation {
    /// The aggregate group: the first folder of the name (`tosca`), or empty for a bare file.
    pub fn group(&self) -> &str {
        self.name.split_once('/').map_or("", |(group, _)| group)
    }

    /// The error-curve data of this mesh, for plotting.
    pub fn curve(&self) -> &ErrorCurve {
        &self.score.curve
    }
}

/// Mean and median of one measure over meshes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Spread {
    /// Arithmetic mean.
    pub mean: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
}

impl Spread {
    /// The spread of `values`; `None` when there are none.
    pub fn of(values: impl Iterator<Item = f64>) -> Option<Self> {
        let mut sorted: Vec<f64> = values.collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let median = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        Some(Self {
            mean: sorted.iter().sum::<f64>() / n as f64,
            median,
        })
    }
}

/// The measures of a group of meshes.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Aggregate {
    /// `all`, or a folder prefix such as `tosca`.
    pub group: String,
    /// Meshes evaluated in it.
    pub meshes: usize,
    /// d_C (eq. 23).
    pub d_c: Spread,
    /// The Princeton curve at 0.05.
    pub within_0_05: Spread,
    /// The Princeton curve at 0.1.
    pub within_0_1: Spread,
    /// Kim et al. correspondence rate.
    pub correspondence_rate: Spread,
    /// The representatives' figures, when any mesh of the group had them scored.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub representatives: Option<RepresentativesAggregate>,
}

/// The representatives of a group's meshes, taken together: on how many meshes the map the
/// run ranked first is the reflection where its search decided (most, ≥ 2/3, of the
/// representatives within 0.1·√area of their true partners), and how exactly it places the
/// representatives of those meshes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RepresentativesAggregate {
    /// Meshes whose representatives were scored.
    pub meshes: usize,
    /// Of those, the meshes with ≥ 2/3 of them within 0.1 ([`crate::score::PointScore::mostly_within_0_1`]).
    pub reflection_first: usize,
    /// Over the representatives of those meshes together, the fraction within 0.05.
    pub within_0_05: f64,
}

impl RepresentativesAggregate {
    /// Over the scored representatives of `scores`; none when no score has them.
    pub fn of<'a>(scores: impl Iterator<Item = &'a MeshScore>) -> Option<Self> {
        let (mut meshes, mut first, mut within, mut count) = (0, 0, 0, 0);
        for points in scores.filter_map(|s| s.representatives.as_ref()) {
            meshes += 1;
            if !points.mostly_within_0_1() {
                continue;
            }
            first += 1;
            let errors = points.errors.iter().flatten();
            within += errors.clone().filter(|&&e| e <= 0.05).count();
            count += errors.count();
        }
        (meshes > 0).then(|| Self {
            meshes,
            reflection_first: first,
            within_0_05: within as f64 / count.max(1) as f64,
        })
    }
}

/// Aggregates over all meshes, then over each folder prefix (when there is more than one
/// prefix), in name order. Empty when `evaluations` is.
pub fn aggregate(evaluations: &[MeshEvaluation]) -> Vec<Aggregate> {
    let summarise = |group: &str, members: &[&MeshEvaluation]| -> Option<Aggregate> {
        let spread = |f: fn(&MeshScore) -> f64| Spread::of(members.iter().map(|e| f(&e.score)));
        Some(Aggregate {
            group: group.to_string(),
            meshes: members.len(),
            d_c: spread(|s| s.d_c)?,
            within_0_05: spread(|s| s.within_0_05)?,
            within_0_1: spread(|s| s.within_0_1)?,
            correspondence_rate: spread(|s| s.correspondence_rate)?,
            representatives: RepresentativesAggregate::of(members.iter().map(|e| &e.score)),
        })
    };
    let all: Vec<&MeshEvaluation> = evaluations.iter().collect();
    let mut groups: Vec<&str> = evaluations.iter().map(MeshEvaluation::group).collect();
    groups.sort_unstable();
    groups.dedup();
    let mut aggregates: Vec<Aggregate> = summarise("all", &all).into_iter().collect();
    if groups.len() > 1 {
        for group in groups {
            let members: Vec<&MeshEvaluation> =
                all.iter().copied().filter(|e| e.group() == group).collect();
            let label = if group.is_empty() { "(none)" } else { group };
            aggregates.extend(summarise(label, &members));
        }
    }
    aggregates
}

/// Writes `path` atomically: `fill` writes a temporary file in the same folder, which is
/// then renamed over `path`.
fn write_atomically(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), EvaluationError> {
    let fail = |source: std::io::Error| EvaluationError::Write {
        path: path.to_owned(),
        source,
    };
    let folder = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let mut file = tempfile::NamedTempFile::new_in(folder).map_err(fail)?;
    fill(&mut file).map_err(fail)?;
    file.as_file().sync_all().map_err(fail)?;
    file.persist(path).map_err(|e| fail(e.error))?;
    Ok(())
}

fn csv_error(e: csv::Error) -> std::io::Error {
    std::io::Error::other(e)
}

fn optional(value: Option<f64>) -> String {
    value.map(|v| v.to_string()).unwrap_or_default()
}

/// Writes `eval.csv`: one row per mesh with every scalar of its [`MeshScore`].
pub fn write_eval_csv(path: &Path, evaluations: &[MeshEvaluation]) -> Result<(), EvaluationError> {
    write_atomically(path, |out| {
        let mut csv = csv::Writer::from_writer(out);
        csv.write_record([
            "id",
            "mesh",
            "d_c",
            "within_0_05",
            "within_0_1",
            "correspondence_rate",
            "mean_error",
            "diameter",
            "scored",
            "eligible",
            "input_vertices",
            "no_partner",
            "dropped_by_cleaning",
            "unmapped",
            "image_off_mesh",
            "run_seconds",
            "eval_seconds",
            "representatives_scored",
            "representatives_within_0_05",
            "representatives_within_0_1",
        ])
        .map_err(csv_error)?;
        for e in evaluations {
            let s = &e.score;
            csv.write_record([
                e.id.clone(),
                e.name.clone(),
                s.d_c.to_string(),
                s.within_0_05.to_string(),
                s.within_0_1.to_string(),
                s.correspondence_rate.to_string(),
                s.mean_error.to_string(),
                s.diameter.to_string(),
                s.scored.to_string(),
                s.eligible.to_string(),
                s.input_vertices.to_string(),
                s.left_out.no_partner.to_string(),
                s.left_out.dropped_by_cleaning.to_string(),
                s.left_out.unmapped.to_string(),
                s.left_out.image_off_mesh.to_string(),
                optional(e.run_seconds),
                e.eval_seconds.to_string(),
                optional(
                    s.representatives
                        .as_ref()
                        .map(|r| r.errors.iter().flatten().count() as f64),
                ),
                optional(s.representatives.as_ref().map(|r| r.within_0_05)),
                optional(s.representatives.as_ref().map(|r| r.within_0_1)),
            ])
            .map_err(csv_error)?;
        }
        csv.flush()
    })
}

/// Writes `curves.csv`: a `threshold` column, then one column per mesh (its id) holding the
/// fraction of its scored vertices within each threshold.
pub fn write_curves_csv(
    path: &Path,
    evaluations: &[MeshEvaluation],
) -> Result<(), EvaluationError> {
    write_atomically(path, |out| {
        let mut csv = csv::Writer::from_writer(out);
        let header = std::iter::once("threshold".to_string())
            .chain(evaluations.iter().map(|e| e.id.clone()));
        csv.write_record(header).map_err(csv_error)?;
        let thresholds = evaluations
            .first()
            .map(|e| e.curve().thresholds.clone())
            .unwrap_or_default();
        for (row, threshold) in thresholds.iter().enumerate() {
            let values = std::iter::once(threshold.to_string()).chain(
                evaluations
                    .iter()
                    .map(|e| optional(e.curve().fractions.get(row).copied())),
            );
            csv.write_record(values).map_err(csv_error)?;
        }
        csv.flush()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curve::princeton_curve;
    use crate::score::{LeftOut, PointScore};

    fn evaluation(name: &str, errors: &[f64], d_c: f64) -> MeshEvaluation {
        MeshEvaluation {
            id: name.replace('/', "__"),
            name: name.into(),
            run_seconds: Some(1.5),
            eval_seconds: 0.25,
            score: MeshScore {
                input_vertices: 10,
                eligible: errors.len(),
                scored: errors.len(),
                left_out: LeftOut {
                    no_partner: 10 - errors.len(),
                    ..LeftOut::default()
                },
                diameter: 2.0,
                mean_error: 2.0 * d_c,
                d_c,
                curve: princeton_curve(errors),
                within_0_05: crate::curve::fraction_within(errors, 0.05),
                within_0_1: crate::curve::fraction_within(errors, 0.1),
                correspondence_rate: crate::curve::correspondence_rate(errors),
                representatives: None,
            },
        }
    }

    #[test]
    fn spread_takes_the_middle_of_an_even_count() {
        let s = Spread::of([4.0, 1.0, 2.0, 10.0].into_iter()).unwrap();
        assert_eq!(s.mean, 4.25);
        assert_eq!(s.median, 3.0);
        assert_eq!(Spread::of([3.0, 1.0, 2.0].into_iter()).unwrap().median, 2.0);
        assert!(Spread::of(std::iter::empty()).is_none());
    }

    #[test]
    fn aggregates_are_over_all_meshes_then_per_folder_prefix() {
        let evaluations = [
            evaluation("tosca/cat0.off", &[0.0, 0.2], 0.1),
            evaluation("tosca/cat1.off", &[0.0, 0.0], 0.0),
            evaluation("shrec16/kid01.off", &[0.3, 0.3], 0.4),
        ];
        let aggregates = aggregate(&evaluations);
        let groups: Vec<&str> = aggregates.iter().map(|a| a.group.as_str()).collect();
        assert_eq!(groups, ["all", "shrec16", "tosca"]);
        assert_eq!(aggregates[0].meshes, 3);
        assert!((aggregates[0].d_c.mean - 0.5 / 3.0).abs() < 1e-15);
        assert_eq!(aggregates[0].d_c.median, 0.1);
        assert_eq!(aggregates[2].d_c.mean, 0.05);
        assert_eq!(aggregates[2].within_0_05.mean, 0.75);
        assert_eq!(aggregates[1].correspondence_rate.mean, 0.0);
        assert_eq!(aggregate(&evaluations[..1]).len(), 1);
        assert!(aggregate(&[]).is_empty());
    }

    #[test]
    fn representatives_count_the_meshes_mostly_near_and_pool_those_meshes_points() {
        let points = |errors: &[Option<f64>]| {
            let scored: Vec<f64> = errors.iter().flatten().copied().collect();
            Some(PointScore {
                errors: errors.to_vec(),
                within_0_05: crate::curve::fraction_within(&scored, 0.05),
                within_0_1: crate::curve::fraction_within(&scored, 0.1),
            })
        };
        let mut meshes = [
            evaluation("a/first.off", &[0.0], 0.0),
            evaluation("a/second.off", &[0.0], 0.0),
            evaluation("a/wrong.off", &[0.0], 0.0),
            evaluation("a/none.off", &[0.0], 0.0),
        ];
        // 3 of 3 within 0.1, 2 within 0.05; 2 of 3 within 0.1 (just most), 1 within 0.05;
        // 1 of 3: not the reflection, left out of the pooled fraction.
        meshes[0].score.representatives = points(&[Some(0.01), Some(0.02), Some(0.08), None]);
        meshes[1].score.representatives = points(&[Some(0.0), Some(0.09), Some(0.5)]);
        meshes[2].score.representatives = points(&[Some(0.0), Some(0.3), Some(0.5)]);
        let all = RepresentativesAggregate::of(meshes.iter().map(|e| &e.score)).unwrap();
        assert_eq!((all.meshes, all.reflection_first), (3, 2));
        assert_eq!(all.within_0_05, 3.0 / 6.0);
        assert_eq!(aggregate(&meshes)[0].representatives, Some(all));
        assert!(RepresentativesAggregate::of(meshes[3..].iter().map(|e| &e.score)).is_none());
    }

    #[test]
    fn csv_files_hold_a_row_per_mesh_and_per_threshold() {
        let dir = tempfile::tempdir().unwrap();
        let mut evaluations = [
            evaluation("tosca/cat0.off", &[0.0, 0.2], 0.1),
            evaluation("shrec16/kid01.off", &[0.3, 0.3], 0.4),
        ];
        evaluations[1].score.representatives = Some(PointScore {
            errors: vec![Some(0.01), None, Some(0.2)],
            within_0_05: 0.5,
            within_0_1: 0.5,
        });
        let eval = dir.path().join("eval.csv");
        write_eval_csv(&eval, &evaluations).unwrap();
        let text = std::fs::read_to_string(&eval).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(
            lines[0].starts_with("id,mesh,d_c,within_0_05"),
            "{}",
            lines[0]
        );
        assert!(
            lines[1].starts_with("tosca__cat0.off,tosca/cat0.off,0.1,0.5,0.5,0.5,"),
            "{}",
            lines[1]
        );
        // No representatives: empty cells; two of three scored, one of them within 0.05.
        assert!(lines[1].ends_with(",8,0,0,0,1.5,0.25,,,"), "{}", lines[1]);
        assert!(lines[2].ends_with(",1.5,0.25,2,0.5,0.5"), "{}", lines[2]);
        let curves = dir.path().join("curves.csv");
        write_curves_csv(&curves, &evaluations).unwrap();
        let text = std::fs::read_to_string(&curves).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), crate::curve::PRINCETON_STEPS + 2);
        assert_eq!(lines[0], "threshold,tosca__cat0.off,shrec16__kid01.off");
        assert_eq!(lines[1], "0,0.5,0");
        assert_eq!(lines[21], "0.05,0.5,0");
        assert_eq!(lines[101], "0.25,1,0");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(leftovers.len(), 2, "no temporary files are left behind");
    }
}
