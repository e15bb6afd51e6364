//! `load`: reads a mesh file (OBJ, PLY, glTF/GLB, OFF, STL, `.gz`). Its cache key includes
//! the file's content, not its path or modification time.

use std::sync::Arc;

use sample_engine::{
    Context, Fingerprint, KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, Value, fingerprint_of,
};

use crate::MeshValue;

pub(crate) struct Load;

fn path(params: &Params) -> Result<&str, String> {
    params
        .text("path")
        .filter(|p| !p.is_empty())
        .ok_or_else(|| "parameter `path` is empty".to_owned())
}

impl NodeKind for Load {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "load",
            version: 1,
            doc: "Reads a mesh file: OBJ, PLY, glTF/GLB, OFF or STL (gzip read transparently).",
            inputs: vec![],
            outputs: vec![PortSpec {
                name: "mesh",
                ty: "Mesh",
                doc: "the mesh, vertices as in the file",
            }],
            params: vec![ParamSpec {
                name: "path",
                kind: ParamKind::Path,
                default: ParamValue::Path(String::new()),
                doc: "the mesh file, relative to the graph file",
            }],
        }
    }
    fn reads(&self, params: &Params) -> Vec<std::path::PathBuf> {
        path(params).map(|p| vec![p.into()]).unwrap_or_default()
    }
    fn external_fingerprint(&self, params: &Params) -> Result<Option<Fingerprint>, String> {
        let p = path(params)?;
        let bytes = std::fs::read(p).map_err(|e| format!("{p}: {e}"))?;
        Ok(Some(fingerprint_of(&bytes[..])))
    }
    fn eval(&self, _inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let loaded = sample_mesh_io::load(std::path::Path::new(path(params)?)).map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(MeshValue::new(loaded.mesh))])
    }
}
