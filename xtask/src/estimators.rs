//! `cargo xtask estimators`: the registered estimators, as a list or as the markdown table of
//! `docs/architecture.md` (which a test keeps equal to the registry's).
//!
//! ```text
//! cargo xtask estimators [--markdown]
//! ```

use anyhow::Result;
use clap::Args;
use segslam_estimators::Registry;

/// Arguments of `cargo xtask estimators`.
#[derive(Debug, Args)]
pub(crate) struct EstimatorsArgs {
    /// Print the markdown table of `docs/architecture.md` instead of the list.
    #[arg(long)]
    markdown: bool,
}

/// Runs `cargo xtask estimators`.
pub(crate) fn run(args: &EstimatorsArgs, registry: &Registry) -> Result<()> {
    if args.markdown {
        print!("{}", registry.markdown_table());
        return Ok(());
    }
    for r in registry.iter() {
        let c = r.capabilities();
        let mut flags = vec![format!("maps {}", c.kinds())];
        if c.shape_constraints {
            flags.push("shape constraints".into());
        }
        if c.deferred_work {
            flags.push("deferred work".into());
        }
        let variants: Vec<&str> = r.variants()?.into_iter().map(|v| v.label).collect();
        if !variants.is_empty() {
            flags.push(format!("variants {}", variants.join(", ")));
        }
        println!("{:<14} {}\n{:<14} ({})", r.name(), r.description(), "", flags.join("; "));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    const BEGIN: &str = "<!-- estimators:begin (cargo xtask estimators --markdown) -->\n";
    const END: &str = "<!-- estimators:end -->";

    /// The table in `docs/architecture.md` is the registry's; `UPDATE_EXPECT=1` rewrites it.
    #[test]
    fn the_docs_table_is_the_registrys() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/architecture.md");
        let text = std::fs::read_to_string(&path).expect("docs/architecture.md");
        let (Some(a), Some(b)) = (text.find(BEGIN), text.find(END)) else {
            panic!("docs/architecture.md has no {BEGIN:?} ... {END:?} markers");
        };
        let table = Registry::builtin().markdown_table();
        let current = &text[a + BEGIN.len()..b];
        if current != table {
            if std::env::var_os("UPDATE_EXPECT").is_some() {
                let updated = format!("{}{BEGIN}{table}{}", &text[..a], &text[b..]);
                std::fs::write(&path, updated).expect("writes");
                return;
            }
            panic!(
                "docs/architecture.md's estimator table is stale; run \
                 `UPDATE_EXPECT=1 cargo test -p xtask the_docs_table` (or paste `cargo xtask \
                 estimators --markdown`):\n{table}"
            );
        }
    }
}
