//! Prints one sample of every message type as JSON lines: type name,
//! schema, CDR bytes (hex) and the field values, for the independent decoder
//! check in `tests/check_with_mcap_ros2.py` (Python `mcap-ros2-support`).

use openarm_msgs::samples::{Visit, visit_all};
use openarm_msgs::{Message, encode};

struct Print;

impl Visit for Print {
    fn visit<M: Message + serde::Serialize>(&mut self, msg: &M) {
        let hex: String = encode(msg).iter().map(|b| format!("{b:02x}")).collect();
        let line = serde_json::json!({
            "type": M::TYPE_NAME,
            "schema": M::SCHEMA,
            "cdr_hex": hex,
            "value": serde_json::to_value(msg).expect("plain data"),
        });
        println!("{line}");
    }
}

fn main() {
    visit_all(&mut Print);
}
