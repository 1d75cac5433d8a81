//! `cathsense token`: the REST API's access tokens, kept as hashes in the
//! session store (`server::store`).

use crate::store::{Role, Store};
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct TokenArgs {
    #[command(subcommand)]
    pub command: TokenCommand,
    /// The session store (default: $CATHSENSE_STORE, else
    /// ~/.local/share/cathsense/store.sqlite); `serve --store` must name the
    /// same file.
    #[arg(long, global = true, value_name = "FILE")]
    pub store: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Create a token; it is printed once (only its SHA-256 is kept).
    Add {
        /// operator (moves the robot, changes haptics, estimator and
        /// sessions) or observer (reads everything, changes nothing).
        #[arg(long, value_enum)]
        role: Role,
        /// Who holds it, as logged with every change it makes.
        #[arg(long)]
        name: String,
    },
    /// The tokens by name, with role and creation time (never the secret).
    List,
    /// Revoke a token: requests carrying it get 401 from then on.
    Revoke {
        /// The token's name.
        name: String,
    },
}

/// The store `--store` names, or the default.
pub fn store_path(given: Option<PathBuf>) -> crate::error::Result<PathBuf> {
    given.or_else(Store::default_path).ok_or_else(|| {
        "no store path: give --store FILE (or set CATHSENSE_STORE or HOME)"
            .to_string()
            .into()
    })
}

pub fn run(args: TokenArgs) -> crate::error::Result<()> {
    let path = store_path(args.store)?;
    let store = Store::open(&path).map_err(|e| e.to_string())?;
    match args.command {
        TokenCommand::Add { role, name } => {
            let token = store.add_token(&name, role).map_err(|e| e.to_string())?;
            eprintln!(
                "cathsense: {} token `{name}` added to {}; it is shown once:",
                role.as_str(),
                path.display()
            );
            println!("{token}");
        }
        TokenCommand::List => {
            for token in store.tokens().map_err(|e| e.to_string())? {
                println!(
                    "{}",
                    serde_json::json!({
                        "name": token.name,
                        "role": token.role,
                        "created_unix_s": token.created_unix_s,
                    })
                );
            }
        }
        TokenCommand::Revoke { name } => {
            store.revoke(&name).map_err(|e| e.to_string())?;
            eprintln!("cathsense: token `{name}` revoked in {}", path.display());
        }
    }
    Ok(())
}
