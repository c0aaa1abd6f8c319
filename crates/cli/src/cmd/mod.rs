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

/// The flag that sets a library settings field: `target_error` → `--target-error`.
/// Every command names its flags after the settings fields they set;
/// `tests/docs.rs` checks that out-of-range settings come back naming their flag.
pub fn flag(field: &str) -> String {
    format!("--{}", field.replace('_', "-"))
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
