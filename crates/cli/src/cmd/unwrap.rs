//! `kiln unwrap`: the layout stage alone (generated light-map UVs, TEXCOORD_1,
//! with pictures of the charts), or with `--project` a projection mapping
//! (TEXCOORD_0 or _1 from a formula), written as a glTF.

use super::lightmap::LayoutArgs;
use super::parse_vec3;
use clap::{Args, ValueEnum};
use glam::DVec3;
use kiln_bake::mapping::{self, Projection, ProjectionSettings, ProjectionStats};
use std::path::PathBuf;

#[derive(Args)]
pub struct UnwrapArgs {
    /// Scene to unwrap (.gltf, .glb or .obj).
    pub scene: PathBuf,
    /// Output glTF; its .bin (and, for light-map UVs, <stem>.atlas-<i>.png pictures) go beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Texture coordinates from a formula instead of generated light-map charts
    /// (docs/CONVENTIONS.md, "Projection mappings").
    #[arg(long, value_enum)]
    pub project: Option<ProjectArg>,
    /// The set written: 0 (material UVs; the default with --project) or 1 (light-map UVs; the chart
    /// unwrap writes only this one).
    #[arg(long, value_parser = clap::value_parser!(u32).range(0..=1))]
    pub texcoord: Option<u32>,
    /// --project: the axis, x, y, z (a sign in front flips it) or a vector X,Y,Z in world space
    /// (default y; box projects along the world axes and takes none).
    #[arg(long, value_parser = parse_axis, allow_hyphen_values = true, requires = "project")]
    pub axis: Option<[f64; 3]>,
    /// --project: the centre in world space (default: each node's bounds centre).
    #[arg(long, value_parser = parse_vec3, value_name = "X,Y,Z", allow_hyphen_values = true, requires = "project")]
    pub center: Option<[f32; 3]>,
    /// --project: world units per unit of uv (planar, box, cylindrical's v; default 1).
    #[arg(long, requires = "project")]
    pub scale: Option<f64>,
    /// --project: only the nodes with these names (default: every node with a mesh).
    #[arg(long, num_args = 1.., value_name = "NAME", requires = "project")]
    pub only: Vec<String>,
    /// Light-map unwrap (without --project).
    #[command(flatten)]
    pub layout: LayoutArgs,
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ProjectArg {
    Planar,
    Box,
    Cylindrical,
    Spherical,
}

/// `x`, `-y`, `+z`, or `X,Y,Z`.
fn parse_axis(s: &str) -> Result<[f64; 3], String> {
    let (sign, name) = match s.strip_prefix('-') {
        Some(rest) => (-1.0, rest),
        None => (1.0, s.strip_prefix('+').unwrap_or(s)),
    };
    let unit = match name.to_ascii_lowercase().as_str() {
        "x" => Some([1.0, 0.0, 0.0]),
        "y" => Some([0.0, 1.0, 0.0]),
        "z" => Some([0.0, 0.0, 1.0]),
        _ => None,
    };
    if let Some(u) = unit {
        return Ok(u.map(|c| c * sign));
    }
    let v = parse_vec3(s).map_err(|_| format!("'{s}': expected x, y, z (optionally signed) or X,Y,Z"))?;
    if v.iter().all(|c| *c == 0.0) {
        return Err(format!("'{s}': the axis must not be zero"));
    }
    Ok(v.map(f64::from))
}

pub enum Outcome {
    Layout {
        args: UnwrapArgs,
        /// Boxed: a plan is large, the other outcome small.
        plan: Box<kiln_bake::Plan>,
        files: Vec<PathBuf>,
        seconds: f64,
    },
    Projected {
        args: UnwrapArgs,
        stats: ProjectionStats,
        files: Vec<PathBuf>,
        seconds: f64,
    },
}

pub fn run(a: UnwrapArgs) -> anyhow::Result<Outcome> {
    let t0 = std::time::Instant::now();
    if a.out.extension().is_some_and(|e| e.eq_ignore_ascii_case("glb")) {
        anyhow::bail!(
            "{}: --out must name a .gltf file: kiln unwrap writes JSON glTF with its .bin beside it",
            a.out.display()
        );
    }
    if same_file(&a.scene, &a.out) {
        anyhow::bail!("{}: --out would overwrite the input scene", a.out.display());
    }
    let scene = kiln_scene::load(&a.scene)?;
    let Some(project) = a.project else {
        if a.texcoord == Some(0) {
            anyhow::bail!("--texcoord 0 needs --project: the chart unwrap writes light-map UVs (TEXCOORD_1)");
        }
        let plan = kiln_bake::plan_layout(&scene, &a.layout.settings())?;
        let files = kiln_bake::lightmap::output::write_unwrapped(plan.scene(&scene), &plan, &a.out)?;
        return Ok(Outcome::Layout {
            args: a,
            plan: Box::new(plan),
            files,
            seconds: t0.elapsed().as_secs_f64(),
        });
    };
    let projection = match project {
        ProjectArg::Planar => Projection::Planar,
        ProjectArg::Box => Projection::Box,
        ProjectArg::Cylindrical => Projection::Cylindrical,
        ProjectArg::Spherical => Projection::Spherical,
    };
    if projection == Projection::Box && a.axis.is_some() {
        anyhow::bail!("--axis does not apply to --project box: each triangle projects along its dominant world axis");
    }
    let settings = ProjectionSettings {
        projection,
        texcoord: a.texcoord.unwrap_or(0),
        axis: a.axis.map_or(DVec3::Y, DVec3::from_array),
        center: a.center.map(|c| DVec3::from_array(c.map(f64::from))),
        scale: a.scale,
        only: a.only.clone(),
    };
    let mut p = mapping::project(&scene, &settings)?;
    let (files, warnings) = mapping::write(&p, &a.out)?;
    p.stats.warnings.extend(warnings);
    Ok(Outcome::Projected {
        args: a,
        stats: p.stats,
        files,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// True when both paths name one existing file.
fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}
