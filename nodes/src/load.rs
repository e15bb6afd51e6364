//! `load`: reads a mesh file (OBJ, PLY, glTF/GLB, OFF, STL, `.gz`). Its cache key includes
//! the file's content, not its path or modification time. The bytes hashed for the key are the
//! bytes parsed: the file is read once per evaluation, so a save landing in between (as under
//! `sample watch`) cannot give a result that disagrees with its key.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use sample_engine::{Context, Fingerprint, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value};

use crate::MeshValue;
use crate::port_type;

/// The load kind, holding the bytes last read for each path until they are parsed.
#[derive(Default)]
pub(crate) struct Load {
    read: Mutex<HashMap<String, Vec<u8>>>,
}

fn path(params: &Params) -> Result<&str, NodeError> {
    Some(params.text("path")?)
        .filter(|p| !p.is_empty())
        .ok_or_else(|| "parameter `path` is empty".into())
}

impl NodeKind for Load {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "load",
            version: 1,
            doc: "Reads a mesh file: OBJ, PLY, glTF/GLB, OFF or STL (gzip read transparently).",
            inputs: vec![],
            outputs: vec![PortSpec::new(
                "mesh",
                port_type::MESH,
                "the mesh, vertices as in the file",
            )],
            params: vec![ParamSpec::path("path", "the mesh file, relative to the graph file")],
        }
    }
    fn reads(&self, params: &Params) -> Vec<std::path::PathBuf> {
        path(params).map(|p| vec![p.into()]).unwrap_or_default()
    }
    fn external_fingerprint(&self, params: &Params) -> Result<Option<Fingerprint>, NodeError> {
        let p = path(params)?;
        let (fp, bytes) =
            crate::file_fingerprints::file_fingerprint_with(std::path::Path::new(p), sample_mesh_io::read_regular_file)
                .map_err(|e| e.to_string())?;
        // Kept (one file per path, replaced on the next read) for `eval` to parse; a file not
        // read (unchanged since it was last hashed) is read by `eval` if it runs.
        if let Some(bytes) = bytes {
            let mut read = self.read.lock().unwrap_or_else(|e| e.into_inner());
            read.insert(p.to_owned(), bytes);
        }
        Ok(Some(fp))
    }
    fn eval(&self, _inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let p = path(params)?;
        let held = self.read.lock().unwrap_or_else(|e| e.into_inner()).remove(p);
        let path = std::path::Path::new(p);
        let bytes = match held {
            Some(bytes) => bytes,
            None => sample_mesh_io::read_regular_file(path).map_err(|e| e.to_string())?,
        };
        let loaded =
            sample_mesh_io::load_bytes_with_progress(path, &bytes, &|f| ctx.progress(f)).map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(MeshValue::new(loaded.mesh))])
    }
}
