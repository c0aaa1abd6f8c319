//! One module per command: its flags (clap) and the library call they become.
//! Flags are validated for form here; the library validates ranges and names
//! the settings field, which [`flag`] turns back into the flag.

pub mod check;
pub mod lightmap;
pub mod merge;
pub mod normal;
pub mod preview;
pub mod unwrap;

use clap::Args;
use kiln_bake::lightmap::shard::Shard;

/// The flag that sets a library settings field: `target_error` → `--target-error`.
/// Every command names its flags after the settings fields they set;
/// `tests/docs.rs` checks that out-of-range settings come back naming their flag.
pub fn flag(field: &str) -> String {
    format!("--{}", field.replace('_', "-"))
}

/// `--shard` and `--shards`, for the bakes that split over processes.
#[derive(Args)]
pub struct ShardArgs {
    /// Bake only shard I of N (0-based) and write a partial bake to --out (a directory)
    /// for `kiln merge`; `auto` reads I and N from a Slurm job array (SLURM_ARRAY_TASK_ID,
    /// _COUNT, _MIN, _STEP) or a Kubernetes Indexed Job (JOB_COMPLETION_INDEX, with --shards N).
    #[arg(long, value_name = "I/N|auto")]
    pub shard: Option<String>,
    /// With --shard auto under a Kubernetes Indexed Job: the number of shards (the Job's
    /// completions); under Slurm, checked against SLURM_ARRAY_TASK_COUNT.
    #[arg(long, value_name = "N", requires = "shard")]
    pub shards: Option<u32>,
}

impl ShardArgs {
    /// The shard asked for, and where it came from (None: a whole bake).
    pub fn resolve(&self) -> anyhow::Result<Option<(Shard, String)>> {
        Ok(match self.shard.as_deref() {
            None => None,
            Some("auto") => Some(auto_shard(self.shards, &|k| std::env::var(k).ok())?),
            Some(s) => Some((Shard::parse(s)?, format!("--shard {s}"))),
        })
    }
}

/// `--shard auto`: the shard a scheduler gave this process, from its variables
/// (read through `var`), and which it was.
///
/// Slurm job arrays (`sbatch --array=A-B[:S]`) export SLURM_ARRAY_TASK_ID,
/// SLURM_ARRAY_TASK_COUNT, SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_STEP: the
/// shard is (ID − MIN) / STEP of COUNT. Kubernetes Indexed Jobs export only
/// JOB_COMPLETION_INDEX (0-based); the count, the Job's `completions`, comes from
/// `--shards`.
pub fn auto_shard(shards: Option<u32>, var: &dyn Fn(&str) -> Option<String>) -> anyhow::Result<(Shard, String)> {
    let num = |k: &str| -> anyhow::Result<Option<u32>> {
        var(k)
            .map(|v| {
                v.trim()
                    .parse::<u32>()
                    .map_err(|_| anyhow::anyhow!("--shard auto: {k}='{v}' is not a whole number"))
            })
            .transpose()
    };
    if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
        let Some(count) = num("SLURM_ARRAY_TASK_COUNT")? else {
            anyhow::bail!("--shard auto: SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not");
        };
        let (min, step) = (
            num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0),
            num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1),
        );
        if id < min || (id - min) % step != 0 {
            anyhow::bail!("--shard auto: SLURM_ARRAY_TASK_ID={id} is not in the array {min}..(step {step})");
        }
        if let Some(n) = shards.filter(|n| *n != count) {
            anyhow::bail!("--shard auto: --shards {n} but the Slurm array has SLURM_ARRAY_TASK_COUNT={count} tasks");
        }
        let shard = Shard::new((id - min) / step, count)?;
        return Ok((
            shard,
            format!("Slurm array task {id} of {count} (SLURM_ARRAY_TASK_MIN={min}, STEP={step})"),
        ));
    }
    if let Some(index) = num("JOB_COMPLETION_INDEX")? {
        let Some(count) = shards else {
            anyhow::bail!(
                "--shard auto: JOB_COMPLETION_INDEX={index} (a Kubernetes Indexed Job) needs --shards N, the Job's completions"
            );
        };
        return Ok((
            Shard::new(index, count)?,
            format!("Kubernetes JOB_COMPLETION_INDEX={index} of --shards {count}"),
        ));
    }
    anyhow::bail!(
        "--shard auto: no scheduler variables: neither SLURM_ARRAY_TASK_ID (sbatch --array) nor JOB_COMPLETION_INDEX (a Kubernetes Indexed Job) is set; give --shard I/N"
    )
}

/// Flags every baking command shares.
#[derive(Args)]
pub struct RunArgs {
    /// Seed of the sample sequences: same seed, same bits.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar and no summary.
    #[arg(long, short)]
    pub quiet: bool,
}

impl RunArgs {
    /// Run `f` on a pool of `--threads` workers; also returns the pool's size.
    pub fn in_pool<T: Send>(&self, f: impl FnOnce() -> T + Send) -> anyhow::Result<(T, usize)> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads.unwrap_or(0))
            .build()
            .map_err(|e| anyhow::anyhow!("thread pool: {e}"))?;
        Ok((pool.install(f), pool.current_num_threads()))
    }
}

pub fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{e} in '{s}'"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("'{s}': expected three finite numbers X,Y,Z")),
    }
}

pub fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v = parse_vec3(s).map_err(|_| format!("'{s}': expected R,G,B"))?;
    if v.iter().all(|x| *x >= 0.0) {
        Ok(v)
    } else {
        Err(format!("'{s}': components must be finite and non-negative"))
    }
}
