//! The session store: one SQLite file (WAL) holding the API's tokens and
//! the recorded sessions (`sessions`). Its schema is
//! versioned (`PRAGMA user_version`); each migration runs once, in order,
//! in a transaction, and a file written by a newer CathSense is refused.
//!
//! Tokens are stored as their SHA-256 only; a presented token is hashed
//! and compared with every stored hash in constant time.

use rusqlite::{params, Connection, OptionalExtension};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Duration;
use subtle::ConstantTimeEq;

pub mod analyses;
pub mod sessions;

/// The schema this build reads and writes.
pub const SCHEMA_VERSION: i64 = 5;

/// The migrations, the k-th bringing the schema from version k to k + 1.
const MIGRATIONS: [&str; 5] = [
    "
    CREATE TABLE tokens (
        name TEXT PRIMARY KEY,
        role TEXT NOT NULL CHECK (role IN ('operator', 'observer')),
        sha256 BLOB NOT NULL,
        created_unix_s REAL NOT NULL
    );
    ",
    "
    CREATE TABLE sessions (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL,
        started_unix_s REAL NOT NULL,
        stopped_unix_s REAL,
        state TEXT NOT NULL CHECK (state IN ('recording', 'complete', 'incomplete')),
        software_version TEXT NOT NULL,
        config TEXT NOT NULL
    );
    CREATE TABLE frames (
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        t_s REAL NOT NULL,
        frame_t_s REAL NOT NULL,
        points_mm TEXT NOT NULL,
        inserted_length_mm REAL,
        estimate TEXT NOT NULL,
        frame_insertion_force_n REAL,
        rendered_insertion_force_n REAL NOT NULL,
        rendered_axial_force_n REAL NOT NULL,
        rendered_uncertainty_n REAL NOT NULL,
        rendered_state TEXT NOT NULL,
        reference_insertion_force_n REAL
    );
    CREATE INDEX frames_by_session ON frames (session_id, t_s);
    CREATE TABLE events (
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        t_s REAL NOT NULL,
        label TEXT NOT NULL
    );
    ",
    // The devices beside each frame: the robot's encoders, target and
    // interlock, the wrist sensor's rotation (JSON; NULL before schema 3).
    "
    ALTER TABLE frames ADD COLUMN devices TEXT;
    ",
    // Re-analyses of a session (`cathsense reanalyze`): a method and
    // catheter over its recorded frames, written whole in one transaction.
    "
    CREATE TABLE analyses (
        id INTEGER PRIMARY KEY,
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        method TEXT NOT NULL,
        catheter TEXT NOT NULL,
        software_version TEXT NOT NULL,
        created_unix_s REAL NOT NULL,
        UNIQUE (session_id, method, catheter)
    );
    CREATE TABLE analysis_frames (
        analysis_id INTEGER NOT NULL REFERENCES analyses(id) ON DELETE CASCADE,
        t_s REAL NOT NULL,
        estimate TEXT NOT NULL,
        frame_insertion_force_n REAL,
        rendered_insertion_force_n REAL NOT NULL,
        rendered_uncertainty_n REAL NOT NULL,
        rendered_state TEXT NOT NULL
    );
    CREATE INDEX analysis_frames_by_analysis ON analysis_frames (analysis_id, t_s);
    ",
    // The reference sensor's axial component beside its insertion force
    // (a replayed session shows both; NULL before schema 5).
    "
    ALTER TABLE frames ADD COLUMN reference_axial_force_n REAL;
    ",
];

/// How long a writer waits for another's lock before failing, so two
/// servers (or a server and `cathsense token`) can share one store.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// What a token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Reads everything and changes everything an operator may: moves the
    /// robot, changes haptics and estimator, starts, stops and deletes
    /// sessions.
    Operator,
    /// Reads everything, changes nothing.
    Observer,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Operator => "operator",
            Role::Observer => "observer",
        }
    }

    fn parse(text: &str) -> Option<Role> {
        match text {
            "operator" => Some(Role::Operator),
            "observer" => Some(Role::Observer),
            _ => None,
        }
    }
}

/// A stored token, without its secret.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TokenInfo {
    pub name: String,
    pub role: Role,
    /// Seconds since the Unix epoch.
    pub created_unix_s: f64,
}

/// The store, open.
pub struct Store {
    connection: Connection,
    path: PathBuf,
}

/// Why the store cannot be used: one line naming the file.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {problem}")]
    File { path: String, problem: String },
    #[error("a token named `{0}` exists; revoke it first (`cathsense token revoke {0}`)")]
    TokenExists(String),
    #[error("no token named `{0}`")]
    NoToken(String),
    #[error("a token name is 1-64 letters, digits, `-`, `_` or `.`, got `{0}`")]
    TokenName(String),
    #[error("session {0} is recording: stop it first")]
    Recording(i64),
    #[error("no session {0}")]
    NoSession(i64),
    #[error("session {0} is {1}, not recording")]
    NotRecording(i64, String),
    #[error("session {0} is recording: stop it before deleting it")]
    StillRecording(i64),
}

impl Store {
    /// Where the store lives unless `--store` says: `$CATHSENSE_STORE`,
    /// else `$XDG_DATA_HOME/cathsense/store.sqlite`, else
    /// `~/.local/share/cathsense/store.sqlite`.
    pub fn default_path() -> Option<PathBuf> {
        let env = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
        if let Some(path) = env("CATHSENSE_STORE") {
            return Some(path.into());
        }
        let data = env("XDG_DATA_HOME")
            .map(PathBuf::from)
            .or_else(|| env("HOME").map(|h| Path::new(&h).join(".local/share")))?;
        Some(data.join("cathsense/store.sqlite"))
    }

    /// Opens (creating it and its folder if needed) and migrates the store
    /// at `path`; refuses one of a newer schema.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        let fail = |problem: String| StoreError::File {
            path: path.display().to_string(),
            problem,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| fail(format!("cannot create its folder: {e}")))?;
        }
        let mut connection =
            Connection::open(path).map_err(|e| fail(format!("cannot open: {e}")))?;
        connection
            .busy_timeout(BUSY_TIMEOUT)
            .and_then(|()| connection.pragma_update(None, "journal_mode", "WAL"))
            .and_then(|()| connection.pragma_update(None, "synchronous", "NORMAL"))
            .and_then(|()| connection.pragma_update(None, "foreign_keys", "ON"))
            .map_err(|e| fail(format!("not a CathSense store: {e}")))?;
        let version: i64 = connection
            .pragma_query_value(None, "user_version", |row| row.get(0))
            .map_err(|e| fail(format!("not a CathSense store: {e}")))?;
        if version > SCHEMA_VERSION {
            return Err(fail(format!(
                "written by a newer CathSense (schema {version}; this one reads up to \
                 {SCHEMA_VERSION}): upgrade, or give another --store"
            )));
        }
        for (k, migration) in MIGRATIONS.iter().enumerate().skip(version.max(0) as usize) {
            let next = k as i64 + 1;
            let transaction = connection
                .transaction()
                .map_err(|e| fail(format!("cannot migrate: {e}")))?;
            transaction
                .execute_batch(migration)
                .and_then(|()| transaction.pragma_update(None, "user_version", next))
                .and_then(|()| transaction.commit())
                .map_err(|e| fail(format!("cannot migrate to schema {next}: {e}")))?;
        }
        Ok(Store {
            connection,
            path: path.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn failed(&self, e: rusqlite::Error) -> StoreError {
        StoreError::File {
            path: self.path.display().to_string(),
            problem: e.to_string(),
        }
    }

    /// Creates a token `name` with `role`; returns the secret, which is not
    /// kept (only its SHA-256 is).
    pub fn add_token(&self, name: &str, role: Role) -> Result<String, StoreError> {
        let valid_name = (1..=64).contains(&name.len())
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
        if !valid_name {
            return Err(StoreError::TokenName(name.to_string()));
        }
        let secret: [u8; 32] = rand::random();
        let token = format!("cst_{}", hex(&secret));
        let created = crate::clock::now_unix_s();
        let inserted = self.connection.execute(
            "INSERT INTO tokens (name, role, sha256, created_unix_s) VALUES (?1, ?2, ?3, ?4)",
            params![name, role.as_str(), sha256(&token).to_vec(), created],
        );
        match inserted {
            Ok(_) => Ok(token),
            Err(rusqlite::Error::SqliteFailure(e, _))
                if e.code == rusqlite::ErrorCode::ConstraintViolation =>
            {
                Err(StoreError::TokenExists(name.to_string()))
            }
            Err(e) => Err(self.failed(e)),
        }
    }

    /// Every token, by name.
    pub fn tokens(&self) -> Result<Vec<TokenInfo>, StoreError> {
        Ok(self
            .token_rows()?
            .into_iter()
            .map(|(info, _)| info)
            .collect())
    }

    /// Every token with its SHA-256, by name.
    fn token_rows(&self) -> Result<Vec<(TokenInfo, Vec<u8>)>, StoreError> {
        let mut statement = self
            .connection
            .prepare_cached("SELECT name, role, created_unix_s, sha256 FROM tokens ORDER BY name")
            .map_err(|e| self.failed(e))?;
        let rows = statement
            .query_map([], |row| {
                Ok((
                    row.get::<_, String>(0)?,
                    row.get::<_, String>(1)?,
                    row.get::<_, f64>(2)?,
                    row.get::<_, Vec<u8>>(3)?,
                ))
            })
            .map_err(|e| self.failed(e))?;
        let mut tokens = Vec::new();
        for row in rows {
            let (name, role, created_unix_s, hash) = row.map_err(|e| self.failed(e))?;
            if let Some(role) = Role::parse(&role) {
                let info = TokenInfo {
                    name,
                    role,
                    created_unix_s,
                };
                tokens.push((info, hash));
            }
        }
        Ok(tokens)
    }

    /// Whether any token exists (then every API request needs one).
    pub fn has_tokens(&self) -> Result<bool, StoreError> {
        self.connection
            .query_row("SELECT 1 FROM tokens LIMIT 1", [], |_| Ok(()))
            .optional()
            .map(|found| found.is_some())
            .map_err(|e| self.failed(e))
    }

    /// Revokes token `name`.
    pub fn revoke(&self, name: &str) -> Result<(), StoreError> {
        let removed = self
            .connection
            .execute("DELETE FROM tokens WHERE name = ?1", params![name])
            .map_err(|e| self.failed(e))?;
        if removed == 0 {
            return Err(StoreError::NoToken(name.to_string()));
        }
        Ok(())
    }

    /// The name and role of the token `presented`, if it is one: its
    /// SHA-256 compared with every stored hash in constant time.
    pub fn authenticate(&self, presented: &str) -> Result<Option<(String, Role)>, StoreError> {
        let digest = sha256(presented);
        let mut found = None;
        for (info, hash) in self.token_rows()? {
            let equal: bool = hash.as_slice().ct_eq(digest.as_slice()).into();
            if equal && found.is_none() {
                found = Some((info.name, info.role));
            }
        }
        Ok(found)
    }
}

fn sha256(text: &str) -> [u8; 32] {
    Sha256::digest(text.as_bytes()).into()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A token authenticates by its secret with its role, is listed without
    /// it, can be revoked; names are unique and checked.
    #[test]
    fn tokens_are_kept_as_hashes_and_revocable() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("store.sqlite");
        let store = Store::open(&path).unwrap();
        assert!(!store.has_tokens().unwrap());
        let operator = store.add_token("lab-robot", Role::Operator).unwrap();
        let observer = store.add_token("viewer", Role::Observer).unwrap();
        assert_ne!(operator, observer);
        assert!(store.has_tokens().unwrap());
        assert_eq!(
            store.authenticate(&operator).unwrap(),
            Some(("lab-robot".into(), Role::Operator))
        );
        assert_eq!(
            store.authenticate(&observer).unwrap(),
            Some(("viewer".into(), Role::Observer))
        );
        assert_eq!(store.authenticate("cst_wrong").unwrap(), None);
        assert!(matches!(
            store.add_token("viewer", Role::Operator),
            Err(StoreError::TokenExists(_))
        ));
        assert!(matches!(
            store.add_token("no spaces", Role::Operator),
            Err(StoreError::TokenName(_))
        ));
        let names: Vec<String> = store
            .tokens()
            .unwrap()
            .into_iter()
            .map(|t| t.name)
            .collect();
        assert_eq!(names, ["lab-robot", "viewer"]);
        // The secret itself is nowhere in the file.
        drop(store);
        let bytes = std::fs::read(&path).unwrap();
        let wal = std::fs::read(dir.path().join("store.sqlite-wal")).unwrap_or_default();
        for file in [&bytes, &wal] {
            assert!(!file
                .windows(operator.len())
                .any(|w| w == operator.as_bytes()));
        }
        let store = Store::open(&path).unwrap();
        store.revoke("viewer").unwrap();
        assert_eq!(store.authenticate(&observer).unwrap(), None);
        assert!(matches!(
            store.revoke("viewer"),
            Err(StoreError::NoToken(_))
        ));
    }

    /// A store of an older schema is migrated in place, its rows kept.
    #[test]
    fn an_older_store_is_migrated_keeping_its_sessions() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.sqlite");
        {
            let mut connection = Connection::open(&path).unwrap();
            let transaction = connection.transaction().unwrap();
            for migration in &MIGRATIONS[..2] {
                transaction.execute_batch(migration).unwrap();
            }
            transaction.pragma_update(None, "user_version", 2).unwrap();
            transaction
                .execute(
                    "INSERT INTO sessions (name, started_unix_s, state, software_version, config)
                     VALUES ('before', 1.0, 'complete', '0.0.9', '{}')",
                    [],
                )
                .unwrap();
            transaction.commit().unwrap();
        }
        let store = Store::open(&path).unwrap();
        let version: i64 = store
            .connection
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION);
        let sessions = store.sessions().unwrap();
        assert_eq!((sessions.len(), sessions[0].name.as_str()), (1, "before"));
    }

    /// A store of a newer schema is refused, naming the file and both
    /// versions; a file that is not SQLite is refused.
    #[test]
    fn a_newer_or_foreign_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("new.sqlite");
        drop(Store::open(&path).unwrap());
        let connection = Connection::open(&path).unwrap();
        connection
            .pragma_update(None, "user_version", SCHEMA_VERSION + 1)
            .unwrap();
        drop(connection);
        let error = Store::open(&path).err().unwrap().to_string();
        assert!(error.contains("newer CathSense"), "{error}");
        assert!(error.contains("new.sqlite"), "{error}");
        let foreign = dir.path().join("notes.txt");
        std::fs::write(
            &foreign,
            "not a database, just text long enough to be a header",
        )
        .unwrap();
        let error = Store::open(&foreign).err().unwrap().to_string();
        assert!(error.contains("notes.txt"), "{error}");
    }
}
