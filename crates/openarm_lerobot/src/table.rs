//! Parquet tables through `parquet`'s column writer: flat columns and
//! fixed lists (`LIST` of required elements, the layout pyarrow reads as
//! `list<…>` and Hugging Face `datasets` casts to a fixed-length
//! `Sequence`). Each [`Table::write_row_group`] call is one row group: the
//! exporter writes one per episode, as LeRobot does.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use parquet::basic::{Compression, ConvertedType, LogicalType, Repetition, Type as PhysicalType};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, FloatType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;

use crate::ExportError;

/// The values of one column for some rows.
#[derive(Clone, Debug, PartialEq)]
pub enum Column {
    /// int64
    I64(Vec<i64>),
    /// float (32 bits)
    F32(Vec<f32>),
    /// double
    F64(Vec<f64>),
    /// boolean
    Bool(Vec<bool>),
    /// UTF-8 string
    Str(Vec<String>),
    /// A list per row, flattened (`lengths[r]` values for row `r`).
    ListF32 { values: Vec<f32>, lengths: Vec<usize> },
    /// A list of doubles per row.
    ListF64 { values: Vec<f64>, lengths: Vec<usize> },
    /// A list of int64 per row.
    ListI64 { values: Vec<i64>, lengths: Vec<usize> },
    /// A list of strings per row.
    ListStr { values: Vec<String>, lengths: Vec<usize> },
}

impl Column {
    /// Rows in it.
    pub fn rows(&self) -> usize {
        match self {
            Column::I64(v) => v.len(),
            Column::F32(v) => v.len(),
            Column::F64(v) => v.len(),
            Column::Bool(v) => v.len(),
            Column::Str(v) => v.len(),
            Column::ListF32 { lengths, .. }
            | Column::ListF64 { lengths, .. }
            | Column::ListI64 { lengths, .. }
            | Column::ListStr { lengths, .. } => lengths.len(),
        }
    }

    /// Fixed-length lists of f32 from rows.
    pub fn list_f32(rows: &[Vec<f32>]) -> Self {
        Column::ListF32 {
            values: rows.iter().flatten().copied().collect(),
            lengths: rows.iter().map(Vec::len).collect(),
        }
    }

    /// One row holding one list of f64.
    pub fn one_list_f64(values: Vec<f64>) -> Self {
        let n = values.len();
        Column::ListF64 {
            values,
            lengths: vec![n],
        }
    }

    /// One row holding one list of int64.
    pub fn one_list_i64(values: Vec<i64>) -> Self {
        let n = values.len();
        Column::ListI64 {
            values,
            lengths: vec![n],
        }
    }

    fn append(&mut self, other: Column) -> Result<(), String> {
        match (self, other) {
            (Column::I64(a), Column::I64(b)) => a.extend(b),
            (Column::F32(a), Column::F32(b)) => a.extend(b),
            (Column::F64(a), Column::F64(b)) => a.extend(b),
            (Column::Bool(a), Column::Bool(b)) => a.extend(b),
            (Column::Str(a), Column::Str(b)) => a.extend(b),
            (Column::ListF32 { values, lengths }, Column::ListF32 { values: v, lengths: l }) => {
                values.extend(v);
                lengths.extend(l);
            }
            (Column::ListF64 { values, lengths }, Column::ListF64 { values: v, lengths: l }) => {
                values.extend(v);
                lengths.extend(l);
            }
            (Column::ListI64 { values, lengths }, Column::ListI64 { values: v, lengths: l }) => {
                values.extend(v);
                lengths.extend(l);
            }
            (Column::ListStr { values, lengths }, Column::ListStr { values: v, lengths: l }) => {
                values.extend(v);
                lengths.extend(l);
            }
            (a, b) => return Err(format!("cannot append {} to {}", b.kind(), a.kind())),
        }
        Ok(())
    }

    fn kind(&self) -> &'static str {
        match self {
            Column::I64(_) => "int64",
            Column::F32(_) => "float",
            Column::F64(_) => "double",
            Column::Bool(_) => "bool",
            Column::Str(_) => "string",
            Column::ListF32 { .. } => "list<float>",
            Column::ListF64 { .. } => "list<double>",
            Column::ListI64 { .. } => "list<int64>",
            Column::ListStr { .. } => "list<string>",
        }
    }

    fn leaf_type(&self) -> (PhysicalType, Option<LogicalType>) {
        match self {
            Column::I64(_) | Column::ListI64 { .. } => (PhysicalType::INT64, None),
            Column::F32(_) | Column::ListF32 { .. } => (PhysicalType::FLOAT, None),
            Column::F64(_) | Column::ListF64 { .. } => (PhysicalType::DOUBLE, None),
            Column::Bool(_) => (PhysicalType::BOOLEAN, None),
            Column::Str(_) | Column::ListStr { .. } => (PhysicalType::BYTE_ARRAY, Some(LogicalType::String)),
        }
    }

    fn is_list(&self) -> bool {
        matches!(
            self,
            Column::ListF32 { .. } | Column::ListF64 { .. } | Column::ListI64 { .. } | Column::ListStr { .. }
        )
    }

    fn schema_type(&self, name: &str) -> Result<Type, String> {
        let (physical, logical) = self.leaf_type();
        if !self.is_list() {
            return Type::primitive_type_builder(name, physical)
                .with_repetition(Repetition::REQUIRED)
                .with_logical_type(logical)
                .build()
                .map_err(|e| e.to_string());
        }
        let element = Type::primitive_type_builder("element", physical)
            .with_repetition(Repetition::REQUIRED)
            .with_logical_type(logical)
            .build()
            .map_err(|e| e.to_string())?;
        let list = Type::group_type_builder("list")
            .with_repetition(Repetition::REPEATED)
            .with_fields(vec![Arc::new(element)])
            .build()
            .map_err(|e| e.to_string())?;
        Type::group_type_builder(name)
            .with_repetition(Repetition::REQUIRED)
            .with_logical_type(Some(LogicalType::List))
            .with_converted_type(ConvertedType::LIST)
            .with_fields(vec![Arc::new(list)])
            .build()
            .map_err(|e| e.to_string())
    }
}

/// Definition and repetition levels of a list column of required elements
/// (max definition level 1, max repetition level 1; an empty list is one
/// entry at definition level 0).
fn list_levels(lengths: &[usize]) -> (Vec<i16>, Vec<i16>) {
    let (mut def, mut rep) = (Vec::new(), Vec::new());
    for &n in lengths {
        if n == 0 {
            def.push(0);
            rep.push(0);
        }
        for i in 0..n {
            def.push(1);
            rep.push(i16::from(i > 0));
        }
    }
    (def, rep)
}

/// Named columns of equal row count.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rows {
    /// (name, values), in schema order.
    pub columns: Vec<(String, Column)>,
}

impl Rows {
    /// Add a column.
    pub fn push(&mut self, name: impl Into<String>, column: Column) {
        self.columns.push((name.into(), column));
    }

    /// Rows in it (of the first column).
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |(_, c)| c.rows())
    }

    /// Append `other`'s rows (same columns, same order).
    pub fn append(&mut self, other: Rows) -> Result<(), String> {
        if self.columns.is_empty() {
            *self = other;
            return Ok(());
        }
        if self.columns.len() != other.columns.len() {
            return Err(format!("{} columns, then {}", self.columns.len(), other.columns.len()));
        }
        for ((name, column), (other_name, other_column)) in self.columns.iter_mut().zip(other.columns) {
            if *name != other_name {
                return Err(format!("column {name}, then {other_name}"));
            }
            column.append(other_column).map_err(|e| format!("{name}: {e}"))?;
        }
        Ok(())
    }
}

/// A Parquet file being written, one row group at a time.
pub struct Table {
    path: PathBuf,
    names: Vec<String>,
    writer: SerializedFileWriter<File>,
    rows: u64,
}

impl std::fmt::Debug for Table {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Table")
            .field("path", &self.path)
            .field("rows", &self.rows)
            .finish_non_exhaustive()
    }
}

impl Table {
    /// Create `path` with the schema of `like` (its names and column
    /// types; its rows are not written) and key-value metadata.
    pub fn create(path: &Path, like: &Rows, metadata: Vec<KeyValue>) -> Result<Self, ExportError> {
        let bad = |reason: String| ExportError::Table {
            path: path.to_owned(),
            reason,
        };
        let fields = like
            .columns
            .iter()
            .map(|(name, column)| column.schema_type(name).map(Arc::new))
            .collect::<Result<Vec<_>, _>>()
            .map_err(&bad)?;
        let schema = Type::group_type_builder("schema")
            .with_fields(fields)
            .build()
            .map_err(|e| bad(e.to_string()))?;
        let properties = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_created_by(format!("openarm_lerobot {}", env!("CARGO_PKG_VERSION")))
            .set_key_value_metadata((!metadata.is_empty()).then_some(metadata))
            .build();
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| bad(format!("cannot create the folder: {e}")))?;
        }
        let file = File::create(path).map_err(|e| bad(format!("cannot create: {e}")))?;
        let writer =
            SerializedFileWriter::new(file, Arc::new(schema), Arc::new(properties)).map_err(|e| bad(e.to_string()))?;
        Ok(Self {
            path: path.to_owned(),
            names: like.columns.iter().map(|(n, _)| n.clone()).collect(),
            writer,
            rows: 0,
        })
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Bytes written so far (complete row groups).
    pub fn bytes_written(&self) -> u64 {
        self.writer.bytes_written() as u64
    }

    /// Write `rows` as one row group.
    pub fn write_row_group(&mut self, rows: &Rows) -> Result<(), ExportError> {
        let bad = |reason: String| ExportError::Table {
            path: self.path.clone(),
            reason,
        };
        let names: Vec<&String> = rows.columns.iter().map(|(n, _)| n).collect();
        if names.len() != self.names.len() || names.iter().zip(&self.names).any(|(a, b)| *a != b) {
            return Err(bad(format!(
                "columns {names:?} do not match the file's {:?}",
                self.names
            )));
        }
        let n = rows.rows();
        if let Some((name, c)) = rows.columns.iter().find(|(_, c)| c.rows() != n) {
            return Err(bad(format!("column {name} has {} rows, the first has {n}", c.rows())));
        }
        let mut group = self.writer.next_row_group().map_err(|e| bad(e.to_string()))?;
        for (name, column) in &rows.columns {
            let mut writer = group
                .next_column()
                .map_err(|e| bad(format!("{name}: {e}")))?
                .ok_or_else(|| bad(format!("{name}: the schema has fewer columns")))?;
            let result = match column {
                Column::I64(v) => writer.typed::<Int64Type>().write_batch(v, None, None),
                Column::F32(v) => writer.typed::<FloatType>().write_batch(v, None, None),
                Column::F64(v) => writer.typed::<DoubleType>().write_batch(v, None, None),
                Column::Bool(v) => writer.typed::<BoolType>().write_batch(v, None, None),
                Column::Str(v) => {
                    let v: Vec<ByteArray> = v.iter().map(|s| ByteArray::from(s.as_str())).collect();
                    writer.typed::<ByteArrayType>().write_batch(&v, None, None)
                }
                Column::ListF32 { values, lengths } => {
                    let (def, rep) = list_levels(lengths);
                    writer.typed::<FloatType>().write_batch(values, Some(&def), Some(&rep))
                }
                Column::ListF64 { values, lengths } => {
                    let (def, rep) = list_levels(lengths);
                    writer.typed::<DoubleType>().write_batch(values, Some(&def), Some(&rep))
                }
                Column::ListI64 { values, lengths } => {
                    let (def, rep) = list_levels(lengths);
                    writer.typed::<Int64Type>().write_batch(values, Some(&def), Some(&rep))
                }
                Column::ListStr { values, lengths } => {
                    let (def, rep) = list_levels(lengths);
                    let v: Vec<ByteArray> = values.iter().map(|s| ByteArray::from(s.as_str())).collect();
                    writer.typed::<ByteArrayType>().write_batch(&v, Some(&def), Some(&rep))
                }
            };
            result.map_err(|e| bad(format!("{name}: {e}")))?;
            writer.close().map_err(|e| bad(format!("{name}: {e}")))?;
        }
        group.close().map_err(|e| bad(e.to_string()))?;
        self.rows += n as u64;
        Ok(())
    }

    /// Write the footer and sync the file.
    pub fn finish(self) -> Result<u64, ExportError> {
        let path = self.path.clone();
        let rows = self.rows;
        let file = self.writer.into_inner().map_err(|e| ExportError::Table {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        file.sync_all().map_err(|e| ExportError::Table {
            path,
            reason: format!("cannot sync: {e}"),
        })?;
        Ok(rows)
    }
}

/// Write `rows` as a whole file.
pub fn write_file(path: &Path, rows: &Rows, metadata: Vec<KeyValue>) -> Result<(), ExportError> {
    let mut table = Table::create(path, rows, metadata)?;
    table.write_row_group(rows)?;
    table.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn list_levels_mark_each_list_start() {
        assert_eq!(
            list_levels(&[2, 0, 3]),
            (vec![1, 1, 0, 1, 1, 1], vec![0, 1, 0, 0, 1, 1])
        );
    }

    #[test]
    fn rows_refuse_a_mismatched_append() {
        let mut a = Rows::default();
        a.push("x", Column::I64(vec![1]));
        let mut b = Rows::default();
        b.push("y", Column::I64(vec![2]));
        assert!(a.append(b).is_err());
        let mut c = Rows::default();
        c.push("x", Column::F32(vec![2.0]));
        assert!(a.append(c).expect_err("type").contains("float"));
    }
}
