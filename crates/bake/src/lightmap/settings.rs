//! Settings of a light-map bake and their validation, before any work starts.

use super::directional::Directional;
use super::lights::MixedMode;
use crate::BakeError;
use kiln_scene::LightMode;
use std::path::PathBuf;

pub use crate::texel::MAX_RESOLUTION;
/// Most indirect bounces.
pub const MAX_BOUNCES: u32 = 64;

/// Settings of a light-map bake (the `kiln bake lightmap` flags; bake.json
/// `settings` records them field for field).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LightmapSettings {
    /// Width and height of each atlas in texels.
    pub resolution: u32,
    /// Paths per texel (the cap with `target_error`).
    pub samples: u32,
    /// Indirect bounces (0 = direct light only).
    pub bounces: u32,
    /// Constant sky radiance (linear RGB), used when `sky_map` is None.
    pub sky: [f32; 3],
    /// Equirectangular environment map (.exr or .hdr).
    pub sky_map: Option<PathBuf>,
    /// Seed of the per-texel sample sequences: same seed, same bits.
    pub seed: u64,
    /// Texels kept free around each chart of a generated layout and around a
    /// copied instance layout.
    pub padding: u32,
    /// Generated layouts: texels per world unit (None: fit everything into
    /// `resolution`²).
    pub texel_density: Option<f32>,
    /// Generated layouts at a fixed density: largest atlas side; more atlases when
    /// the charts do not fit one.
    pub max_resolution: u32,
    /// Repack authored TEXCOORD_1 islands at uniform density too.
    pub repack: bool,
    /// Also write a picture of each atlas's charts (`atlas-<i>.png`).
    pub atlas_picture: bool,
    /// Adaptive sampling: aim for this estimated relative RMSE over the bake,
    /// spending paths where texels are noisy (see [`super::adaptive`]); `samples`
    /// stays the cap. None: `samples` everywhere.
    pub target_error: Option<f32>,
    /// Adaptive sampling: paths every texel traces first.
    pub min_samples: u32,
    /// Bake light maps only for instances whose node name is listed (empty: all).
    /// The rest of the scene still occludes and bounces light.
    pub only: Vec<String>,
    /// Denoise each atlas within its charts after tracing (see [`super::denoise`]).
    /// Off: the estimate as traced.
    pub denoise: bool,
    /// How indirect light is estimated. Manifests written before the field
    /// existed were path-traced.
    #[serde(default = "Estimator::path")]
    pub estimator: Estimator,
    /// Compact copies of every atlas written beside its EXR, sorted, without
    /// repeats (docs/CONVENTIONS.md, "Compact encodings"). Empty: the EXR alone
    /// (and a manifest identical to one written before the field existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub encodings: Vec<crate::io::compact::Encoding>,
    /// Spread each texel's samples over its square (the part its chart covers
    /// and that lies outside geometry): a box-filtered texel. Off: every sample
    /// from the texel's one sample point. Manifests written before the field
    /// existed were point-sampled.
    #[serde(default)]
    pub footprint: bool,
    /// What the bake stores of the light's direction beside E/π (see
    /// [`super::directional`]). `none` writes no `-dir` files and a manifest
    /// identical to one written before the field existed (which baked none).
    #[serde(default = "Directional::none", skip_serializing_if = "Directional::is_none")]
    pub directional: Directional,
    /// Bake modes by light name (`--light-mode NAME=MODE`), over the scene's
    /// `extras.kiln.mode` (see docs/CONVENTIONS.md, "Mixed lighting"). Absent
    /// from manifests when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub light_modes: Vec<(String, LightMode)>,
    /// What a mixed light leaves in the bake (`--mixed`). Absent from manifests
    /// when baked-indirect (the default).
    #[serde(default, skip_serializing_if = "MixedMode::is_baked_indirect")]
    pub mixed: MixedMode,
    /// Light probes baked beside the light maps (`--probes`, see
    /// [`super::probes`]). Absent from manifests when None.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probes: Option<super::probes::ProbeSettings>,
    /// Reflection probes (`--reflection-probe`, `--reflection-size`,
    /// `--reflection-samples`, see [`super::reflection`]). The scene's probe
    /// nodes are baked with the defaults when None. Absent from manifests when None.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflections: Option<super::reflection::ReflectionSettings>,
    /// Where the last pass traces indirect light (`--indirect`, see
    /// [`super::sparse`]). Absent from manifests when dense (every texel).
    #[serde(default, skip_serializing_if = "Indirect::is_dense")]
    pub indirect: Indirect,
    /// How generated layouts pack their charts (`--packing`). Absent from
    /// manifests when `shape` (the default, and what earlier bakes did).
    #[serde(default, skip_serializing_if = "Packing::is_shape")]
    pub packing: Packing,
    /// Stitch light-map seams: where a smooth surface is cut into two charts,
    /// the texels along the cut move so that both sides' bilinear lookups
    /// agree (`--seams`, see [`super::seams`]). Manifests written before the
    /// field existed were not stitched.
    #[serde(default)]
    pub seams: bool,
}

/// How charts of a generated layout are packed into atlases (`--packing`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Packing {
    /// Each chart's rasterized shape, nested into the others' concavities:
    /// the densest atlases (uvunwrap's `Packing::Shape`).
    #[default]
    Shape,
    /// Charts in rows by height, compacted (uvunwrap's `Packing::Fast`): an
    /// order of magnitude faster with a thousand charts or more, for about a
    /// tenth less texel density (docs/CONVENTIONS.md, "Generated light-map UVs").
    Fast,
}

impl Packing {
    fn is_shape(&self) -> bool {
        *self == Packing::Shape
    }

    /// The flag's spelling (`shape`, `fast`).
    pub fn name(self) -> &'static str {
        match self {
            Packing::Shape => "shape",
            Packing::Fast => "fast",
        }
    }
}

/// Where the last pass traces indirect light (`--indirect`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Indirect {
    /// At every texel, with its own samples.
    #[default]
    Dense,
    /// At sites `spacing` texels apart (and where checks between them
    /// disagree), interpolated over each chart's constrained Delaunay
    /// triangulation; direct light stays per texel (see [`super::sparse`]).
    Sparse { spacing: u32 },
}

impl Indirect {
    fn is_dense(&self) -> bool {
        *self == Indirect::Dense
    }

    /// The flag's spelling of the mode (`dense`, `sparse`).
    pub fn name(self) -> &'static str {
        match self {
            Indirect::Dense => "dense",
            Indirect::Sparse { .. } => "sparse",
        }
    }
}

/// How a bake estimates indirect light (`--estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// Every sample a full path to its end (pbrt-v4's path integrator): unbiased,
    /// the mode of reference bakes and the exact analytic tests.
    Path,
    /// Bounces in passes, each reading the previous pass's light maps at its hits
    /// (see [`super::cache`]): biased by the light map's resolution, consistent.
    /// The default: on the demo and the Cornell box it reaches the path
    /// estimator's 3 % and 1.5 % errors 4.1–11× sooner (`kiln-bench curve`).
    #[default]
    Cache,
}

impl Estimator {
    fn path() -> Estimator {
        Estimator::Path
    }

    pub fn name(self) -> &'static str {
        match self {
            Estimator::Path => "path",
            Estimator::Cache => "cache",
        }
    }
}

impl Default for LightmapSettings {
    fn default() -> Self {
        LightmapSettings {
            resolution: 512,
            samples: 256,
            bounces: 3,
            sky: [0.0; 3],
            sky_map: None,
            seed: 0,
            padding: 2,
            texel_density: None,
            max_resolution: 4096,
            repack: false,
            atlas_picture: false,
            target_error: None,
            min_samples: 32,
            only: Vec::new(),
            denoise: true,
            estimator: Estimator::Cache,
            encodings: Vec::new(),
            footprint: true,
            directional: Directional::Auto,
            light_modes: Vec::new(),
            mixed: MixedMode::BakedIndirect,
            probes: None,
            reflections: None,
            indirect: Indirect::Dense,
            packing: Packing::Shape,
            seams: true,
        }
    }
}

impl LightmapSettings {
    /// The settings the layout stage reads (`kiln unwrap` needs no more).
    pub fn validate_layout(&self) -> Result<(), BakeError> {
        if self.resolution == 0 || self.resolution > MAX_RESOLUTION {
            return Err(BakeError::setting(
                "resolution",
                format!("must be 1..={MAX_RESOLUTION}, got {}", self.resolution),
            ));
        }
        if let Some(t) = self.texel_density
            && !(t > 0.0 && t.is_finite())
        {
            return Err(BakeError::setting(
                "texel_density",
                format!("must be positive, got {t}"),
            ));
        }
        Ok(())
    }

    /// Every setting of a bake, before any work starts.
    pub fn validate(&self) -> Result<(), BakeError> {
        self.validate_layout()?;
        if self.samples == 0 {
            return Err(BakeError::setting("samples", "must be at least 1"));
        }
        if let Some(e) = self.target_error
            && !(e > 0.0 && e.is_finite())
        {
            return Err(BakeError::setting("target_error", format!("must be positive, got {e}")));
        }
        if self.bounces > MAX_BOUNCES {
            return Err(BakeError::setting(
                "bounces",
                format!("must be at most {MAX_BOUNCES}, got {}", self.bounces),
            ));
        }
        if let Indirect::Sparse { spacing } = self.indirect {
            let max = super::sparse::MAX_SPACING;
            if !(2..=max).contains(&spacing) {
                return Err(BakeError::setting(
                    "indirect_spacing",
                    format!("must be 2..={max}, got {spacing}"),
                ));
            }
            if self.target_error.is_some() {
                return Err(BakeError::setting(
                    "indirect",
                    "sparse traces a fixed number of samples per site: it does not combine with a target error",
                ));
            }
        }
        if let Some(p) = &self.probes {
            p.validate()?;
        }
        if let Some(r) = &self.reflections {
            r.validate()?;
        }
        if !self.sky.iter().all(|c| c.is_finite() && *c >= 0.0) {
            return Err(BakeError::setting(
                "sky",
                format!("must be finite and non-negative, got {:?}", self.sky),
            ));
        }
        Ok(())
    }
}
