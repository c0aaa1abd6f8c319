//! The progress bar: indicatif, on a terminal only.

/// indicatif bar for the texel stages, shown only on a terminal (never with --quiet).
pub struct Bar(Option<indicatif::ProgressBar>);

impl Bar {
    pub fn new(quiet: bool) -> Bar {
        if quiet || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            return Bar(None);
        }
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} texels, {eta} left")
                .expect("valid template")
                .progress_chars("=> "),
        );
        Bar(Some(b))
    }
}

impl kiln_bake::Progress for Bar {
    fn stage(&self, name: &str, total: u64) {
        if let Some(b) = &self.0 {
            b.set_length(total);
            b.set_position(0);
            b.set_message(name.to_string());
        }
    }
    fn advance(&self, n: u64) {
        if let Some(b) = &self.0 {
            b.inc(n);
        }
    }
    fn finish_stage(&self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}
