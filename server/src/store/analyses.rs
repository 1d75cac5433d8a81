//! Re-analyses of recorded sessions (`cathsense reanalyze`): a method and
//! catheter run again over a session's recorded frames, kept beside the
//! original. Each is written whole in one transaction, so an interrupted
//! re-analysis leaves nothing half done and a second run redoes only the
//! sessions it had not finished.

use super::{Store, StoreError};
use crate::clock::now_unix_s;
pub use protocol::AnalysisInfo;
use rusqlite::{params, OptionalExtension};

/// One frame of a re-analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisFrame {
    /// From the session's start, s (the recorded frame's).
    pub t_s: f64,
    /// The frame's estimate line (as `estimate` prints it), JSON.
    pub estimate: String,
    pub frame_insertion_force_n: Option<f64>,
    /// The safe output: insertion force and 1-sigma, N, and its state.
    pub rendered_insertion_force_n: f64,
    pub rendered_uncertainty_n: f64,
    pub rendered_state: String,
}

impl Store {
    /// The re-analysis of session `session_id` by `method` with `catheter`,
    /// if one is stored.
    pub fn analysis(
        &self,
        session_id: i64,
        method: &str,
        catheter: &str,
    ) -> Result<Option<AnalysisInfo>, StoreError> {
        self.connection
            .query_row(
                "SELECT a.id, a.session_id, a.method, a.catheter, a.software_version,
                    a.created_unix_s,
                    (SELECT COUNT(*) FROM analysis_frames f WHERE f.analysis_id = a.id)
                 FROM analyses a WHERE a.session_id = ?1 AND a.method = ?2 AND a.catheter = ?3",
                params![session_id, method, catheter],
                |row| {
                    Ok(AnalysisInfo {
                        id: row.get(0)?,
                        session_id: row.get(1)?,
                        method: row.get(2)?,
                        catheter: row.get(3)?,
                        software_version: row.get(4)?,
                        created_unix_s: row.get(5)?,
                        frames: row.get::<_, i64>(6)?.max(0) as u64,
                    })
                },
            )
            .optional()
            .map_err(|e| self.failed(e))
    }

    /// Stores a re-analysis whole, in one transaction (replacing one by the
    /// same method and catheter).
    pub fn save_analysis(
        &mut self,
        session_id: i64,
        method: &str,
        catheter: &str,
        frames: &[AnalysisFrame],
    ) -> Result<AnalysisInfo, StoreError> {
        let path = self.path.display().to_string();
        let fail = |e: rusqlite::Error| StoreError::File {
            path: path.clone(),
            problem: e.to_string(),
        };
        let transaction = self.connection.transaction().map_err(fail)?;
        transaction
            .execute(
                "DELETE FROM analyses WHERE session_id = ?1 AND method = ?2 AND catheter = ?3",
                params![session_id, method, catheter],
            )
            .map_err(fail)?;
        transaction
            .execute(
                "INSERT INTO analyses (session_id, method, catheter, software_version, created_unix_s)
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![session_id, method, catheter, env!("CARGO_PKG_VERSION"), now_unix_s()],
            )
            .map_err(fail)?;
        let id = transaction.last_insert_rowid();
        {
            let mut insert = transaction
                .prepare(
                    "INSERT INTO analysis_frames (analysis_id, t_s, estimate, frame_insertion_force_n,
                        rendered_insertion_force_n, rendered_uncertainty_n, rendered_state)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                )
                .map_err(fail)?;
            for f in frames {
                insert
                    .execute(params![
                        id,
                        f.t_s,
                        f.estimate,
                        f.frame_insertion_force_n,
                        f.rendered_insertion_force_n,
                        f.rendered_uncertainty_n,
                        f.rendered_state
                    ])
                    .map_err(fail)?;
            }
        }
        transaction.commit().map_err(fail)?;
        self.analysis(session_id, method, catheter)?
            .ok_or(StoreError::NoSession(session_id))
    }

    /// Every re-analysis of session `session_id`, oldest first.
    pub fn analyses(&self, session_id: i64) -> Result<Vec<AnalysisInfo>, StoreError> {
        let mut statement = self
            .connection
            .prepare("SELECT method, catheter FROM analyses WHERE session_id = ?1 ORDER BY id")
            .map_err(|e| self.failed(e))?;
        let keys: Vec<(String, String)> = statement
            .query_map(params![session_id], |row| Ok((row.get(0)?, row.get(1)?)))
            .map_err(|e| self.failed(e))?
            .collect::<Result<_, _>>()
            .map_err(|e| self.failed(e))?;
        keys.iter()
            .filter_map(|(m, c)| self.analysis(session_id, m, c).transpose())
            .collect()
    }

    /// The frames of re-analysis `analysis_id`, in time order.
    pub fn analysis_frames(&self, analysis_id: i64) -> Result<Vec<AnalysisFrame>, StoreError> {
        let mut statement = self
            .connection
            .prepare(
                "SELECT t_s, estimate, frame_insertion_force_n, rendered_insertion_force_n,
                    rendered_uncertainty_n, rendered_state
                 FROM analysis_frames WHERE analysis_id = ?1 ORDER BY t_s",
            )
            .map_err(|e| self.failed(e))?;
        let rows = statement
            .query_map(params![analysis_id], |row| {
                Ok(AnalysisFrame {
                    t_s: row.get(0)?,
                    estimate: row.get(1)?,
                    frame_insertion_force_n: row.get(2)?,
                    rendered_insertion_force_n: row.get(3)?,
                    rendered_uncertainty_n: row.get(4)?,
                    rendered_state: row.get(5)?,
                })
            })
            .map_err(|e| self.failed(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.failed(e))
    }
}
