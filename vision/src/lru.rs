//! A least-recently-used map bounded in bytes, shared by the caches of a map read by window.

use std::collections::HashMap;
use std::hash::Hash;

/// Entries with their sizes, evicted oldest-used first to stay within a budget.
pub(crate) struct ByteLru<K, V> {
    entries: HashMap<K, (V, usize, u64)>,
    bytes: usize,
    tick: u64,
}

impl<K: Hash + Eq + Clone, V> Default for ByteLru<K, V> {
    fn default() -> Self {
        Self {
            entries: HashMap::new(),
            bytes: 0,
            tick: 0,
        }
    }
}

impl<K: Hash + Eq + Clone, V> ByteLru<K, V> {
    /// Bytes held.
    pub(crate) fn bytes(&self) -> usize {
        self.bytes
    }

    /// The entry of `key`, marked as just used.
    pub(crate) fn get(&mut self, key: &K) -> Option<&V> {
        self.tick += 1;
        let tick = self.tick;
        self.entries.get_mut(key).map(|e| {
            e.2 = tick;
            &e.0
        })
    }

    /// Keeps `value` of `bytes` under `key`, first evicting the least recently used entries
    /// until it fits `budget_bytes` (or none is left); returns it.
    pub(crate) fn insert(&mut self, key: K, value: V, bytes: usize, budget_bytes: usize) -> &V {
        if let Some((_, b, _)) = self.entries.remove(&key) {
            self.bytes -= b;
        }
        while self.bytes + bytes > budget_bytes && !self.entries.is_empty() {
            let oldest = self
                .entries
                .iter()
                .min_by_key(|(_, e)| e.2)
                .map(|(k, _)| k.clone());
            if let Some((_, b, _)) = oldest.and_then(|k| self.entries.remove(&k)) {
                self.bytes -= b;
            }
        }
        self.tick += 1;
        self.bytes += bytes;
        let tick = self.tick;
        &self
            .entries
            .entry(key)
            .insert_entry((value, bytes, tick))
            .into_mut()
            .0
    }
}
