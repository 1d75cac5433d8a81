//! Inputs shared by the subcommands: catheters and line-oriented readers.

use crate::error::Error;
use estimators::catheter::{self, Catheter};
use std::io::BufRead;
use std::path::Path;

/// A built-in catheter id, or a catheter JSON file (docs/formats.md contract).
pub fn load_catheter(spec: &str) -> crate::error::Result<Catheter> {
    load_catheter_text(spec).map_err(Error::Catheter)
}

fn load_catheter_text(spec: &str) -> Result<Catheter, String> {
    if catheter::builtin_ids().contains(&spec) {
        return Catheter::builtin(spec).map_err(|e| e.to_string());
    }
    let library = catheter_library_dir();
    let in_library = library.as_ref().map(|dir| dir.join(format!("{spec}.json")));
    if let Some(path) = in_library.filter(|p| is_library_id(spec) && p.is_file()) {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        return Catheter::from_json(spec, &text).map_err(|e| format!("{}: {e}", path.display()));
    }
    let text = std::fs::read_to_string(Path::new(spec)).map_err(|e| {
        let mut ids: Vec<String> = catheter::builtin_ids()
            .iter()
            .map(|s| s.to_string())
            .collect();
        ids.extend(library_ids(library.as_deref()));
        format!(
            "{spec}: not a catheter id and cannot read it as a file ({e}); catheters: {}",
            ids.join(", ")
        )
    })?;
    Catheter::from_json(spec, &text).map_err(|e| format!("{spec}: {e}"))
}

/// Every id a catheter loads by: the built-in ones, then the library's.
pub fn catheter_ids() -> Vec<String> {
    let mut ids: Vec<String> = catheter::builtin_ids()
        .iter()
        .map(|s| s.to_string())
        .collect();
    for id in library_ids(catheter_library_dir().as_deref()) {
        if is_library_id(&id) && !ids.contains(&id) {
            ids.push(id);
        }
    }
    ids
}

/// A catheter by id (built in or in the library; never a path).
pub fn library_catheter(id: &str) -> Result<Catheter, String> {
    if !is_library_id(id) {
        return Err(format!("`{id}` is not a catheter id"));
    }
    load_catheter_text(id)
}

/// Writes `catheter` into the library `dir` as `id` (beside, then renamed:
/// a crash never leaves half a file); returns the file.
pub fn save_to_library(
    dir: &Path,
    id: &str,
    catheter: &Catheter,
) -> Result<std::path::PathBuf, String> {
    if !is_library_id(id) {
        return Err(format!(
            "`{id}` is not a library id (letters, digits, -, _, .)"
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: cannot create: {e}", dir.display()))?;
    let path = dir.join(format!("{id}.json"));
    let partial = dir.join(format!(".{id}.json.partial"));
    std::fs::write(&partial, catheter.to_file_json())
        .and_then(|_| std::fs::rename(&partial, &path))
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    Ok(path)
}

/// What the console and the API show of a catheter.
pub fn catheter_info(catheter: &Catheter) -> protocol::CatheterInfo {
    protocol::CatheterInfo {
        id: catheter.id.clone(),
        length_mm: catheter.length_mm,
        outer_diameter_mm: catheter.outer_diameter_mm,
        bending_stiffness_nmm2: catheter.bending_stiffness_nmm2(),
        stiffness_rel_uncertainty: catheter.stiffness_rel_uncertainty,
    }
}

/// The catheter library, where `cathsense catheter identify --save ID`
/// writes ID.json: `$CATHSENSE_CATHETERS`, else
/// `$XDG_DATA_HOME/cathsense/catheters`, else
/// `~/.local/share/cathsense/catheters`.
pub fn catheter_library_dir() -> Option<std::path::PathBuf> {
    let env = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
    if let Some(dir) = env("CATHSENSE_CATHETERS") {
        return Some(dir.into());
    }
    let data = env("XDG_DATA_HOME")
        .map(std::path::PathBuf::from)
        .or_else(|| env("HOME").map(|h| Path::new(&h).join(".local/share")))?;
    Some(data.join("cathsense/catheters"))
}

/// Whether `id` can name a library entry (letters, digits, `-`, `_`, `.`,
/// not a path).
pub fn is_library_id(id: &str) -> bool {
    !id.is_empty()
        && !id.starts_with('.')
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// The ids in the library, sorted.
pub fn library_ids(dir: Option<&Path>) -> Vec<String> {
    let Some(entries) = dir.and_then(|d| std::fs::read_dir(d).ok()) else {
        return Vec::new();
    };
    let mut ids: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".json"))
                .map(str::to_string)
        })
        .collect();
    ids.sort();
    ids
}

/// A file, or standard input for `-`, with the name to use in messages.
pub fn open_input(path: &str) -> crate::error::Result<(String, Box<dyn BufRead>)> {
    if path == "-" {
        return Ok(("<stdin>".into(), Box::new(std::io::stdin().lock())));
    }
    let file = std::fs::File::open(path).map_err(|e| Error::file(path, "read", e))?;
    Ok((path.to_string(), Box::new(std::io::BufReader::new(file))))
}

/// Streams a frames JSON Lines input (file or `-`) to standard output: each
/// frame, checked against the contract line by line, goes through
/// `per_frame`, whose JSON result is written and flushed at once (so the
/// subcommand works in a live pipe). Malformed input stops with an error
/// naming the line and field; a closed output (`| head`) stops quietly.
pub fn stream_frames<T: serde::Serialize>(
    input: &str,
    mut per_frame: impl FnMut(&devices::input::Frame) -> T,
) -> crate::error::Result<()> {
    use std::io::Write;
    let (name, reader) = open_input(input)?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut previous_t = None;
    for (i, line) in BufRead::lines(reader).enumerate() {
        let line = line.map_err(|e| Error::file(format!("{name}:{}", i + 1), "read", e))?;
        let Some(frame) = devices::input::parse_frame_line(&name, i + 1, &line, previous_t)? else {
            continue;
        };
        previous_t = Some(frame.t_s);
        let json = serde_json::to_string(&per_frame(&frame))
            .map_err(|e| format!("cannot encode the result of {name}:{}: {e}", i + 1))?;
        match writeln!(out, "{json}").and_then(|_| out.flush()) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
            Err(e) => return Err(Error::file("<stdout>", "write", e)),
        }
    }
    Ok(())
}

/// A registered vessel model (the phantom's tube-network JSON), each error
/// naming the file and the field or line.
pub fn load_vessels(path: &Path) -> crate::error::Result<estimators::vessels::VesselTree> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Error::file(&name, "read", e))?;
    estimators::vessels::VesselTree::from_json(&name, &text)
        .map_err(|e| Error::Failed(e.to_string()))
}
