//! Recorded sessions in the store: their rows, frames and annotations.

use super::{Store, StoreError};
use crate::clock::now_unix_s;
use protocol::{SessionAnnotation, SessionDetail, SessionInfo};
use rusqlite::{params, OptionalExtension};

/// One recorded frame: what the live pipeline saw, estimated and rendered.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// From the session's start, s.
    pub t_s: f64,
    /// The frame's own timestamp, s.
    pub frame_t_s: f64,
    /// The frame's points, mm, as JSON.
    pub points_mm: String,
    pub inserted_length_mm: Option<f64>,
    /// The frame's estimate (or why there is none), as JSON.
    pub estimate: String,
    pub frame_insertion_force_n: Option<f64>,
    /// What the hand felt: insertion and axial force, 1-sigma, N, state.
    pub rendered_insertion_force_n: f64,
    pub rendered_axial_force_n: f64,
    pub rendered_uncertainty_n: f64,
    pub rendered_state: String,
    /// The reference sensor's insertion force and axial component, N, when
    /// there is one (the axial from schema 5).
    pub reference_insertion_force_n: Option<f64>,
    pub reference_axial_force_n: Option<f64>,
    /// The devices beside the frame (robot, wrist), as JSON, if any.
    pub devices: Option<String>,
}

const INFO: &str = "SELECT s.id, s.name, s.started_unix_s, s.stopped_unix_s, s.state,
        (SELECT COUNT(*) FROM frames f WHERE f.session_id = s.id),
        (SELECT MAX(f.t_s) FROM frames f WHERE f.session_id = s.id)
    FROM sessions s";

fn info_row(row: &rusqlite::Row) -> rusqlite::Result<SessionInfo> {
    let started: f64 = row.get(2)?;
    let stopped: Option<f64> = row.get(3)?;
    let last: Option<f64> = row.get(6)?;
    Ok(SessionInfo {
        id: row.get(0)?,
        name: row.get(1)?,
        started_unix_s: started,
        duration_s: stopped.map_or(last.unwrap_or(0.0), |s| s - started),
        frames: row.get::<_, i64>(5)?.max(0) as u64,
        state: row.get(4)?,
    })
}

impl Store {
    /// Marks sessions left `recording` by a server that stopped (killed,
    /// crashed) as `incomplete`; returns how many.
    pub fn recover_interrupted(&self) -> Result<usize, StoreError> {
        self.connection
            .execute(
                "UPDATE sessions SET state = 'incomplete' WHERE state = 'recording'",
                [],
            )
            .map_err(|e| self.failed(e))
    }

    /// Starts a session (none may be recording): its row, with the software
    /// version and `config` (JSON) it is recorded with.
    pub fn start_session(
        &self,
        name: Option<&str>,
        config: &serde_json::Value,
    ) -> Result<SessionInfo, StoreError> {
        if let Some(active) = self.recording()? {
            return Err(StoreError::Recording(active.id));
        }
        let started = now_unix_s();
        let name = name.map_or_else(
            || format!("session at {started:.0} s (Unix)"),
            str::to_string,
        );
        self.connection
            .execute(
                "INSERT INTO sessions (name, started_unix_s, state, software_version, config)
                 VALUES (?1, ?2, 'recording', ?3, ?4)",
                params![name, started, env!("CARGO_PKG_VERSION"), config.to_string()],
            )
            .map_err(|e| self.failed(e))?;
        let id = self.connection.last_insert_rowid();
        self.session_info(id)?.ok_or(StoreError::NoSession(id))
    }

    /// The session recording now, if any.
    pub fn recording(&self) -> Result<Option<SessionInfo>, StoreError> {
        self.connection
            .query_row(&format!("{INFO} WHERE s.state = 'recording'"), [], info_row)
            .optional()
            .map_err(|e| self.failed(e))
    }

    /// Stops session `id` (it must be recording).
    pub fn stop_session(&self, id: i64) -> Result<SessionInfo, StoreError> {
        let changed = self
            .connection
            .execute(
                "UPDATE sessions SET state = 'complete', stopped_unix_s = ?2
                 WHERE id = ?1 AND state = 'recording'",
                params![id, now_unix_s()],
            )
            .map_err(|e| self.failed(e))?;
        let info = self.session_info(id)?.ok_or(StoreError::NoSession(id))?;
        if changed == 0 {
            return Err(StoreError::NotRecording(id, info.state));
        }
        Ok(info)
    }

    /// Annotates recording session `id` at `t_s` from its start.
    pub fn add_event(&self, id: i64, t_s: f64, label: &str) -> Result<(), StoreError> {
        let info = self.session_info(id)?.ok_or(StoreError::NoSession(id))?;
        if info.state != "recording" {
            return Err(StoreError::NotRecording(id, info.state));
        }
        self.connection
            .execute(
                "INSERT INTO events (session_id, t_s, label) VALUES (?1, ?2, ?3)",
                params![id, t_s, label],
            )
            .map(|_| ())
            .map_err(|e| self.failed(e))
    }

    /// Every session, newest first.
    pub fn sessions(&self) -> Result<Vec<SessionInfo>, StoreError> {
        let mut statement = self
            .connection
            .prepare(&format!("{INFO} ORDER BY s.id DESC"))
            .map_err(|e| self.failed(e))?;
        let rows = statement
            .query_map([], info_row)
            .map_err(|e| self.failed(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.failed(e))
    }

    pub fn session_info(&self, id: i64) -> Result<Option<SessionInfo>, StoreError> {
        self.connection
            .query_row(&format!("{INFO} WHERE s.id = ?1"), params![id], info_row)
            .optional()
            .map_err(|e| self.failed(e))
    }

    /// A session with its annotations and what it was recorded with.
    pub fn session(&self, id: i64) -> Result<Option<SessionDetail>, StoreError> {
        let Some(info) = self.session_info(id)? else {
            return Ok(None);
        };
        let (software_version, config): (String, String) = self
            .connection
            .query_row(
                "SELECT software_version, config FROM sessions WHERE id = ?1",
                params![id],
                |row| Ok((row.get(0)?, row.get(1)?)),
            )
            .map_err(|e| self.failed(e))?;
        let mut statement = self
            .connection
            .prepare("SELECT t_s, label FROM events WHERE session_id = ?1 ORDER BY t_s")
            .map_err(|e| self.failed(e))?;
        let events = statement
            .query_map(params![id], |row| {
                Ok(SessionAnnotation {
                    t_s: row.get(0)?,
                    label: row.get(1)?,
                })
            })
            .map_err(|e| self.failed(e))?
            .collect::<Result<_, _>>()
            .map_err(|e| self.failed(e))?;
        Ok(Some(SessionDetail {
            info,
            events,
            software_version,
            config: serde_json::from_str(&config).unwrap_or(serde_json::Value::Null),
            analyses: self.analyses(id)?,
        }))
    }

    /// Deletes session `id` with its frames and annotations (not while it
    /// records).
    pub fn delete_session(&self, id: i64) -> Result<(), StoreError> {
        let info = self.session_info(id)?.ok_or(StoreError::NoSession(id))?;
        if info.state == "recording" {
            return Err(StoreError::StillRecording(id));
        }
        self.connection
            .execute("DELETE FROM sessions WHERE id = ?1", params![id])
            .map(|_| ())
            .map_err(|e| self.failed(e))
    }

    /// Appends frames of session `id` in one transaction.
    pub fn insert_frames(&mut self, id: i64, rows: &[FrameRow]) -> Result<(), StoreError> {
        let path = self.path.display().to_string();
        let fail = |e: rusqlite::Error| StoreError::File {
            path: path.clone(),
            problem: e.to_string(),
        };
        let transaction = self.connection.transaction().map_err(fail)?;
        {
            let mut insert = transaction
                .prepare_cached(
                    "INSERT INTO frames (session_id, t_s, frame_t_s, points_mm, inserted_length_mm,
                        estimate, frame_insertion_force_n, rendered_insertion_force_n,
                        rendered_axial_force_n, rendered_uncertainty_n, rendered_state,
                        reference_insertion_force_n, devices, reference_axial_force_n)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
                )
                .map_err(fail)?;
            for r in rows {
                insert
                    .execute(params![
                        id,
                        r.t_s,
                        r.frame_t_s,
                        r.points_mm,
                        r.inserted_length_mm,
                        r.estimate,
                        r.frame_insertion_force_n,
                        r.rendered_insertion_force_n,
                        r.rendered_axial_force_n,
                        r.rendered_uncertainty_n,
                        r.rendered_state,
                        r.reference_insertion_force_n,
                        r.devices,
                        r.reference_axial_force_n,
                    ])
                    .map_err(fail)?;
            }
        }
        transaction.commit().map_err(fail)
    }

    /// Session `id`'s frames in time order.
    pub fn frames(&self, id: i64) -> Result<Vec<FrameRow>, StoreError> {
        let mut statement = self
            .connection
            .prepare(
                "SELECT t_s, frame_t_s, points_mm, inserted_length_mm, estimate,
                    frame_insertion_force_n, rendered_insertion_force_n, rendered_axial_force_n,
                    rendered_uncertainty_n, rendered_state, reference_insertion_force_n, devices,
                    reference_axial_force_n
                 FROM frames WHERE session_id = ?1 ORDER BY t_s",
            )
            .map_err(|e| self.failed(e))?;
        let rows = statement
            .query_map(params![id], |row| {
                Ok(FrameRow {
                    t_s: row.get(0)?,
                    frame_t_s: row.get(1)?,
                    points_mm: row.get(2)?,
                    inserted_length_mm: row.get(3)?,
                    estimate: row.get(4)?,
                    frame_insertion_force_n: row.get(5)?,
                    rendered_insertion_force_n: row.get(6)?,
                    rendered_axial_force_n: row.get(7)?,
                    rendered_uncertainty_n: row.get(8)?,
                    rendered_state: row.get(9)?,
                    reference_insertion_force_n: row.get(10)?,
                    devices: row.get(11)?,
                    reference_axial_force_n: row.get(12)?,
                })
            })
            .map_err(|e| self.failed(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.failed(e))
    }
}
